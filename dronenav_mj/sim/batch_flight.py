"""The batched flight: B drones flown together in the slots of batch models, tick by tick.

QuadNavVectorEnv's physics. Each copy flies exactly as QuadNavEnv's loop flies its drone (the
same controller law, estimate, forces and checks in the same order, the rules of `sim.rules`):
the ticks run compiled (`sim.batch_kernel.fly_pool`, the per-drone arithmetic of
`sim.flight_kernel`), every tick the law for each flying drone, then one `mj_step(...,
substeps)` per batch model that holds one (`sim.batch_slots`). `Lanes` splits the copies over
several BatchFlights, one thread each, with batch models of their own (B = 8 on 2 cores is 2
lanes of one 4-world model): a lane flies its copies' whole actions without the GIL, so the
lanes run on every core at once and meet once a vector step (the env deals the copies so that
every lane gets a like mix of long and short flights, `Lanes.deal`). A copy's action
ends, exactly as in QuadNavEnv, when it has settled, touched something, tilted past 80° or
reached `max_action_time`; from then on it must not fly, so its state (qpos, qvel, warm start,
controller integrals, estimate, gust) is saved and it leaves the stepped slots: the copies still
flying are packed into the lowest slots, and a batch model with no flying copy is not stepped.
Collisions are read per world: a contact of a copy's drone geom with anything (the pillars,
which the worlds share, its world's movers or the floor; other drones are masked off) ends its
action (Python names the geoms, `SlotPool.contacts_of`). Only the drone state after a step that
ends in a contact can differ from QuadNavEnv's in the last bits (about 1e-15, from the contact
solver), and no output of that step shows it.

**Physical failure** is per copy: a tilt beyond 80° or a bad state (NaN, infinite or beyond
1e10, MuJoCo's test) ends the copy's action as truncated with `info["unstable"]`, and a bad state
never reaches mj_step, because MuJoCo acts on a whole model: it resets all of it on a bad state
(disabled in the batch models) and zeroes every motor when one control is NaN. A MuJoCo warning
is charged to the copies of that model whose state went bad (to all its flying copies when none
did), which stop at the next tick. QuadNavEnv instead lets MuJoCo reset its drone and flies on to
the end of the action, so after such a failure only `physics_steps`, `action_time`, `sim_time` and
`tracking_error` can differ; reward, flags, observation and cell are the same.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numpy as np

from dronenav_mj.maps import Cell, GridMap
from dronenav_mj.sim import rules
from dronenav_mj.sim.batch_control import BatchQuadController
from dronenav_mj.sim.batch_kernel import fly_pool
from dronenav_mj.sim.batch_slots import SlotPool, bad_rows
from dronenav_mj.sim.control import law_constants
from dronenav_mj.sim.estimate import filter_gain
from dronenav_mj.sim.flight_kernel import CONTACT, FlightSpec
from dronenav_mj.sim.movers import min_ticks, mover_xy
from dronenav_mj.sim.rules import Boxes, Flight, PhysicsParams, Pillars

_EMPTY3 = np.zeros((0, 0, 0))
"""What fly_pool gets for noise, gust increments or mover tracks that a flight does not have."""


class CopyStates(NamedTuple):
    """Every copy's drone state between flights, one row per copy (the vector env's arrays)."""

    qpos: np.ndarray
    qvel: np.ndarray
    warm: np.ndarray
    """The contact solver's warm start."""
    integral: np.ndarray
    """The controller's integrals."""
    estimate: np.ndarray
    """The position estimate (sim.estimate) at the last controller tick."""
    wind: np.ndarray
    gust: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    steps: np.ndarray
    """Grid steps taken this episode (the movers' phase)."""
    distance: np.ndarray | None = None
    """Horizontal distance flown this episode, summed tick by tick as evaluate's odometer sums
    a QuadNavEnv's (None: not kept)."""


class BatchFlight:
    """Flies copies' grid actions in a SlotPool under the batched controller."""

    def __init__(
        self,
        pool: SlotPool,
        controller: BatchQuadController,
        params: PhysicsParams,
        grid: GridMap,
        cell_size: float,
        control_dt: float,
        max_ticks: int,
        rotor_radius: float,
        pillars: Pillars | Boxes,
    ) -> None:
        self.pool, self.controller, self.params = pool, controller, params
        self.pillars = pillars
        self.grid, self.cell_size = grid, cell_size
        self.control_dt, self.max_ticks = control_dt, max_ticks
        self.min_ticks = min_ticks(grid, params.max_action_time, control_dt)
        self.rotor_radius = rotor_radius
        self._law = law_constants(controller)
        self._spec = FlightSpec(
            tx=0.0, ty=0.0, tz=0.0, hold=0.0, wind_x=0.0, wind_y=0.0, min_ticks=self.min_ticks, max_ticks=max_ticks, substeps=pool.substeps,
            gain=filter_gain(params.sensor_noise, control_dt), half_dt=0.5 * control_dt,
            drag_xy=params.drag_xy, drag_dz=params.drag_z - params.drag_xy,
            ground=float(params.ground_effect), rotor_radius=rotor_radius,
            decay=rules.gust_decay(control_dt), dt=control_dt,
            settle_p2=rules.SETTLE_POSITION**2, settle_v2=rules.SETTLE_SPEED**2,
            tilt_limit=rules.TILT_LIMIT, noisy=float(params.sensor_noise > 0),
            gusty=float(params.gust > 0), movers=float(bool(grid.movers)),
        ).array()  # fmt: skip

    def mover_xy(self, t: int) -> np.ndarray:
        """World (x, y) of every mover at step t, shape (movers, 2)."""
        return mover_xy(self.grid, t, self.cell_size)

    def fly(
        self,
        states: CopyStates,
        copies: np.ndarray,
        target: np.ndarray,
        hold: np.ndarray,
        starts: list[Cell],
        rngs: list[np.random.Generator],
        fresh_contacts: list[tuple[int, int] | None],
    ) -> list[Flight]:
        """Run the control loop for `copies` until each has settled (unless holding), touched,
        tilted or reached the time cap; their flights (from cells `starts` to world points
        `target`) in the order of `copies`.

        Reads the copies' `states` and saves them back at the end of their flights; draws each
        copy's flight noise from `rngs[i]`; `fresh_contacts[i]`, what copy i touches at its
        reset pose, is its first tick's contact (and is cleared).
        """
        n0 = copies.size
        t_max = self.max_ticks
        pool, p = self.pool, self.params
        # each copy's draws from its own generator, in rules.draw_flight's order (none undisturbed)
        draws = []
        if p.sensor_noise or p.gust:
            draws = [rules.draw_flight(rngs[i], p, self.control_dt, t_max) for i in copies.tolist()]
        noise = _EMPTY3
        if p.sensor_noise:
            noise = np.array([d[0] for d in draws]).reshape(n0, t_max + 1, 3)
        gusts = _EMPTY3
        if p.gust:
            gusts = np.array([d[1] for d in draws]).reshape(n0, t_max, 2)
        mover_from = mover_to = _EMPTY3
        if self.grid.movers:  # each copy's movers go from their step-t to their step-t+1 cells
            steps = states.steps[copies].tolist()
            mover_from = np.array([self.mover_xy(t) for t in steps])
            mover_to = np.array([self.mover_xy(t + 1) for t in steps])
        integral = states.integral[copies]
        gust = states.gust[copies]
        estimate = states.estimate[copies]
        jitter = bool(p.mass_jitter)
        pool.load(
            states.qpos[copies],
            states.qvel[copies],
            states.warm[copies],
            states.wind[copies] + gust,
            states.mass[copies] if jitter else None,
            states.inertia[copies] if jitter else None,
        )
        # a bad state or a model warning stops a copy as unstable before it is stepped again
        broken = bad_rows(states.qpos[copies], states.qvel[copies])
        hit_other = np.full(pool.capacity, -1, dtype=np.int64)
        for j, i in enumerate(copies.tolist()):
            if fresh_contacts[i]:  # the contact at the reset pose is the first tick's
                hit_other[j] = fresh_contacts[i][1]  # type: ignore[index]
                fresh_contacts[i] = None
        out = {
            "ticks": np.zeros(n0, dtype=np.int64),
            "flags": np.zeros((n0, 2), dtype=np.bool_),
            "other": np.full(n0, -1, dtype=np.int64),
            "measured": np.zeros((n0, 3)),
            "qpos": np.zeros((n0, 7)),
            "qvel": np.zeros((n0, 6)),
            "warm": np.zeros((n0, 6)),
            "path": np.zeros((n0, t_max + 1, 3)),
        }
        slot_copy = np.arange(pool.capacity, dtype=np.int64)
        args = (
            *pool.views, pool.warned, self._law, self._spec, pool.park_qpos, pool.hover_ctrl,
            pool.mass0, pool.inertia0, target, ~hold, integral, states.wind[copies], gust,
            estimate, np.zeros((n0, 3)), noise, gusts, mover_from, mover_to, broken, hit_other,
            slot_copy, out["path"], out["ticks"], out["flags"], out["other"], out["measured"],
            out["qpos"], out["qvel"], out["warm"],
        )  # fmt: skip
        n, tick, resume = n0, 0, False
        while True:
            what, tick, n = fly_pool(*args, n, tick, resume)
            if what != CONTACT:
                break
            for slot, pair in pool.contacts_of(n).items():
                hit_other[slot] = pair[1]
            resume = True
        states.qpos[copies] = out["qpos"]
        states.qvel[copies] = out["qvel"]
        states.warm[copies] = out["warm"]
        states.integral[copies] = integral
        if p.sensor_noise:
            states.estimate[copies] = estimate
        states.gust[copies] = gust
        if states.distance is not None:
            for j, i in enumerate(copies.tolist()):
                start = float(states.distance[i])
                states.distance[i] = _odometer(start, out["path"][j], out["ticks"][j])
        return self._flights(out, target, starts)

    def _flights(self, out: dict, target: np.ndarray, starts: list[Cell]) -> list[Flight]:
        """The flights of the results `out`, copy j's from cell `starts[j]` to world point
        `target[j]`."""
        path = out["path"]
        rows = zip(
            out["ticks"].tolist(),
            out["other"].tolist(),
            out["flags"].tolist(),
            out["qpos"][:, :3].tolist(),
            out["measured"].tolist(),
            target.tolist(),
            starts,
            strict=True,
        )
        flights = []
        for j, (ticks, other, (settled, unstable), pos, measured, aim, start) in enumerate(rows):
            xyz = path[j, : ticks + 1]
            flights.append(
                Flight(
                    ticks=ticks,
                    settled=settled,
                    other=other if other >= 0 else None,
                    unstable=unstable,
                    position=tuple(pos),  # type: ignore[arg-type]
                    measured=tuple(measured),  # type: ignore[arg-type]
                    tracking_error=rules.tracking_error(aim, pos),
                    min_clearance=self.pillars.clearance(start, xyz[:, 0], xyz[:, 1], xyz[:, 2]),
                )
            )
        return flights


def _odometer(distance: float, path: np.ndarray, ticks: int) -> float:
    """`distance` plus the horizontal steps of a flight's `path` up to tick `ticks`, added one
    by one in Python floats (the order and rounding of a QuadNavEnv's per-tick sum)."""
    xy = path[: int(ticks) + 1, :2].tolist()
    for (x0, y0), (x1, y1) in zip(xy[:-1], xy[1:]):
        distance += math.hypot(x1 - x0, y1 - y0)
    return distance


class Lanes:
    """BatchFlights over disjoint pools, each flying its share of the copies on a thread of its own.

    A copy's flight does not depend on the slot it flies in, so the split changes no result.
    """

    def __init__(self, lanes: list[BatchFlight]) -> None:
        self.lanes = lanes
        self._executor = ThreadPoolExecutor(len(lanes) - 1) if len(lanes) > 1 else None

    def mover_xy(self, t: int) -> np.ndarray:
        """World (x, y) of every mover at step t, shape (movers, 2)."""
        return self.lanes[0].mover_xy(t)

    def shares(self, n: int) -> list[int]:
        """How many of n copies each lane flies: as even as the lanes' slots allow."""
        out, left = [], n
        for i, lane in enumerate(self.lanes):
            share = min(lane.pool.capacity, -(-left // (len(self.lanes) - i)))
            out.append(share)
            left -= share
        if left:
            raise ValueError(f"{n} copies do not fit the lanes' {n - left} slots")
        return out

    def deal(self, length: np.ndarray) -> list[np.ndarray]:
        """Which of n copies each lane flies (indices into 0..n-1, as many as `shares` says):
        sorted by `length` (a guess of each copy's flight length, longest first) and dealt
        round and back (lane 0, 1, .., 1, 0, ..), so that every lane gets a like mix of long
        and short flights and the lanes end together; a lane's long flights fill its lowest
        slots, which the short ones, ending first, leave without a move."""
        shares = self.shares(length.size)
        order = np.argsort(-length, kind="stable").tolist()
        lanes: list[list[int]] = [[] for _ in shares]
        turn = list(range(len(shares)))
        i = 0
        while i < len(order):
            for lane in turn:
                if i < len(order) and len(lanes[lane]) < shares[lane]:
                    lanes[lane].append(order[i])
                    i += 1
            turn.reverse()
        return [np.array(part, dtype=np.intp) for part in lanes]

    def fly(
        self,
        states: CopyStates,
        copies: np.ndarray,
        target: np.ndarray,
        hold: np.ndarray,
        starts: list[Cell],
        rngs: list[np.random.Generator],
        fresh_contacts: list[tuple[int, int] | None],
        length: np.ndarray | None = None,
    ) -> list[Flight]:
        """BatchFlight.fly of `copies`, split over the lanes (`deal` by `length` when given,
        else in runs); their flights in order."""
        if length is None or len(self.lanes) == 1:
            cuts = np.cumsum([0, *self.shares(copies.size)]).tolist()
            parts = [np.arange(lo, hi) for lo, hi in zip(cuts[:-1], cuts[1:], strict=True)]
        else:
            parts = self.deal(length)
        jobs = [(lane, part) for lane, part in zip(self.lanes, parts, strict=True) if part.size]

        def run(lane: BatchFlight, part: np.ndarray) -> list[Flight]:
            own = [starts[j] for j in part.tolist()]
            return lane.fly(
                states, copies[part], target[part], hold[part], own, rngs, fresh_contacts
            )

        if self._executor is None or len(jobs) == 1:
            results = [run(lane, part) for lane, part in jobs]
        else:
            futures = [self._executor.submit(run, lane, part) for lane, part in jobs[1:]]
            try:
                results = [run(*jobs[0])]
            finally:  # all lanes end before an error leaves
                results += [future.result() for future in futures]
        flights: list[Flight | None] = [None] * copies.size
        for (_, part), done in zip(jobs, results, strict=True):
            for j, flight in zip(part.tolist(), done, strict=True):
                flights[j] = flight
        return flights  # type: ignore[return-value]

    def close(self) -> None:
        """Stop the lanes' threads."""
        if self._executor is not None:
            self._executor.shutdown()
            self._executor = None
