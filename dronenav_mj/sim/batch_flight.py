"""The batched flight: B drones flown together in the slots of batch models, tick by tick.

QuadNavVectorEnv's physics. Each copy flies exactly as QuadNavEnv's loop flies its drone (the
same controller law, estimate, forces and checks in the same order, the rules of `sim.rules`),
under the vectorized controller of `sim.batch_control`, which is the scalar law bit for bit.
Every tick is one array pass of the controller for all flying drones, then one
`mj_step(..., nstep=substeps)` per batch model that holds one (`sim.batch_slots`). `Lanes` splits
the copies over several BatchFlights, one thread each, with batch models of their own (B = 8 on
2 cores is 2 lanes of one 4-world model): a lane flies its copies' whole actions without waiting
for the others, so one lane's Python runs while another's `mj_step` runs (MuJoCo releases the
GIL), and the threads meet once a vector step, not once a tick. A copy's action
ends, exactly as in QuadNavEnv, when it has settled, touched something, tilted past 80° or
reached `max_action_time`; from then on it must not fly, so its state (qpos, qvel, warm start,
controller integrals, estimate, gust) is saved and it leaves the stepped slots: the copies still
flying are packed into the lowest slots, and a batch model with no flying copy is not stepped.
Collisions are read per world: a contact of a copy's drone geom with anything (its world's
pillars, movers or the floor; other worlds are masked off) ends its action. Only the drone state
after a step that ends in a contact can differ from QuadNavEnv's in the last bits (about 1e-15,
from the contact solver), and no output of that step shows it.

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

from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numpy as np

from dronenav_mj.maps import Cell, GridMap
from dronenav_mj.sim import rules
from dronenav_mj.sim.batch_control import BatchQuadController
from dronenav_mj.sim.batch_slots import SlotPool, bad_rows
from dronenav_mj.sim.estimate import filter_gain
from dronenav_mj.sim.movers import MOVER_TIME, min_ticks, mover_xy, smoothstep
from dronenav_mj.sim.rules import Boxes, Flight, PhysicsParams, Pillars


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
        self._filter_gain = filter_gain(params.sensor_noise, control_dt)
        self._half_dt = 0.5 * control_dt
        self._flying = np.zeros(0, dtype=np.intp)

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
        # each copy's draws from its own generator, in rules.draw_flight's order
        draws = [rules.draw_flight(rngs[i], p, self.control_dt, t_max) for i in copies.tolist()]
        # working arrays indexed by slot; slot s flies copy copies[orig[s]]
        work = {
            "orig": np.arange(n0),
            "target": target.copy(),
            "free": ~hold,  # a copy that does not hold its cell may end its action settled
            "integral": states.integral[copies],
            "wind": states.wind[copies],
            "gust": states.gust[copies],
        }
        if p.sensor_noise:
            work["noise"] = np.array([d[0] for d in draws]).reshape(n0, t_max + 1, 3)
            work["estimate"] = states.estimate[copies]
            work["last_v"] = np.zeros((n0, 3))
        if p.gust:
            work["gusts"] = np.array([d[1] for d in draws]).reshape(n0, t_max, 2)
        work["path"] = np.zeros((n0, t_max + 1, 3))  # each slot's drone's path, for min_clearance
        if self.grid.movers:  # each copy's movers go from their step-t to their step-t+1 cells
            steps = states.steps[copies].tolist()
            work["mover_from"] = np.array([self.mover_xy(t) for t in steps])
            work["mover_to"] = np.array([self.mover_xy(t + 1) for t in steps])
        out = {
            "ticks": np.zeros(n0, dtype=np.int64),
            "settled": np.zeros(n0, dtype=bool),
            "unstable": np.zeros(n0, dtype=bool),
            "other": np.full(n0, -1, dtype=np.intp),
            "pos": np.zeros((n0, 3)),
            "measured": np.zeros((n0, 3)),
            "path": np.zeros((n0, t_max + 1, 3)),
        }
        fresh = {j: fresh_contacts[i] for j, i in enumerate(copies.tolist()) if fresh_contacts[i]}
        for i in copies.tolist():
            fresh_contacts[i] = None
        self._flying = copies
        jitter = bool(p.mass_jitter)
        pool.load(
            states.qpos[copies],
            states.qvel[copies],
            states.warm[copies],
            states.wind[copies] + states.gust[copies],
            states.mass[copies] if jitter else None,
            states.inertia[copies] if jitter else None,
        )
        # a bad state or a model warning stops a copy as unstable before it is stepped again
        broken = bad_rows(states.qpos[copies], states.qvel[copies])
        settle_p2, settle_v2 = rules.SETTLE_POSITION**2, rules.SETTLE_SPEED**2
        tilt_limit = rules.TILT_LIMIT
        decay = rules.gust_decay(self.control_dt)
        controller = self.controller
        min_ticks = self.min_ticks
        gusty = "gusts" in work
        n = n0
        tick = 0
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            while True:
                q, v = pool.gather(n)
                m = self._measure(q, v, work, tick)
                work["path"][:n, tick] = q[:, :3]
                hits = fresh if tick == 0 else pool.contacts_of(n)
                # squared norms summed left to right, as QuadNavEnv's `ex * ex + ey * ey + ...`
                sq = q[:, 4:6] * q[:, 4:6]  # qx², qy²
                tilted = sq[:, 0] + sq[:, 1]
                tilted = tilted > tilt_limit
                e = work["target"][:n] - m
                e *= e
                e2 = e[:, 0] + e[:, 1]
                e2 += e[:, 2]
                sq = v[:, :3] * v[:, :3]
                v2 = sq[:, 0] + sq[:, 1]
                v2 += sq[:, 2]
                settled = (e2 < settle_p2) & (v2 < settle_v2)
                done = tilted | broken[:n]
                if tick >= min_ticks:
                    done |= settled & work["free"][:n]
                touched = None
                if hits:  # a contact ends the action before the tilt test, as in QuadNavEnv
                    touched = np.zeros(n, dtype=bool)
                    touched[list(hits)] = True
                    tilted &= ~touched
                    done |= touched
                if tick == t_max:
                    done[:] = True
                if done.any():
                    settled &= ~(tilted if touched is None else touched | tilted)
                    unstable = tilted | broken[:n]
                    self._finish(states, done, tick, q, v, m, settled, unstable, hits, work, out)
                    n = int(n - done.sum())
                    if n == 0:
                        break
                    self._compact(done, work, broken)
                    q, v = pool.gather(n)
                    m = work["estimate"][:n] if "noise" in work else q[:, :3]
                forces = controller.command(m, q, v, work["target"][:n], work["integral"][:n])
                if gusty:
                    g = work["gust"][:n]
                    g *= decay
                    g += work["gusts"][:n, tick]
                force = self._external_force(q, v, forces, work, n, gusty)
                movers = None
                if "mover_from" in work:  # MoverTrack.move's positions, copy by copy
                    s = smoothstep((tick + 1) * self.control_dt / MOVER_TIME)
                    a, b = work["mover_from"][:n], work["mover_to"][:n]
                    movers = a + s * (b - a)
                pool.step(n, forces, force, movers, broken)
                tick += 1
        return [self._flight(out, j, target[j], starts[j]) for j in range(n0)]

    def _flight(self, out: dict, j: int, target: np.ndarray, start: Cell) -> Flight:
        """Flight j of the results `out`, from cell `start` to world point `target`."""
        ticks, other = int(out["ticks"][j]), int(out["other"][j])
        path = out["path"][j, : ticks + 1]
        pos = tuple(out["pos"][j].tolist())
        return Flight(
            ticks=ticks,
            settled=bool(out["settled"][j]),
            other=other if other >= 0 else None,
            unstable=bool(out["unstable"][j]),
            position=pos,  # type: ignore[arg-type]
            measured=tuple(out["measured"][j].tolist()),  # type: ignore[arg-type]
            tracking_error=rules.tracking_error(target.tolist(), pos),
            min_clearance=self.pillars.clearance(start, path[:, 0], path[:, 1], path[:, 2]),
        )

    def _external_force(
        self, q: np.ndarray, v: np.ndarray, forces: np.ndarray, work: dict, n: int, gusty: bool
    ) -> np.ndarray | None:
        """Wind, gust, body drag and ground effect on slots 0..n-1, as the single env computes
        them: (n, 2), or (n, 3) with drag or ground effect; None when nothing changes."""
        p = self.params
        drag_xy, drag_dz = p.drag_xy, p.drag_z - p.drag_xy
        if not (drag_xy or drag_dz or p.ground_effect):
            return work["wind"][:n] + work["gust"][:n] if gusty else None
        qw, qx, qy, qz = q[:, 3], q[:, 4], q[:, 5], q[:, 6]
        b3 = np.empty((n, 3))
        b3[:, 0] = 2.0 * (qx * qz + qw * qy)
        b3[:, 1] = 2.0 * (qy * qz - qw * qx)
        b3[:, 2] = 1.0 - 2.0 * (qx * qx + qy * qy)
        lin = v[:, :3]
        along = b3[:, 0] * lin[:, 0] + b3[:, 1] * lin[:, 1] + b3[:, 2] * lin[:, 2]
        along *= drag_dz
        drag = drag_xy * lin + along[:, None] * b3
        force = np.empty((n, 3))
        force[:, :2] = work["wind"][:n] + work["gust"][:n]
        force[:, 2] = 0.0
        force -= drag
        if p.ground_effect:  # ground_effect_gain of the hub height, on the thrust along b3
            r = self.rotor_radius
            height = np.maximum(q[:, 2], r)
            ratio = r / (4.0 * height)
            ratio *= ratio
            extra = 1.0 / (1.0 - ratio) - 1.0
            thrust = forces[0] + forces[1]
            thrust += forces[2]
            thrust += forces[3]
            extra *= thrust
            force += extra[:, None] * b3
        return force

    def _measure(self, q: np.ndarray, v: np.ndarray, work: dict, tick: int) -> np.ndarray:
        """Positions the controller and the observation see: the estimate of `sim.estimate`
        (the single env's operations in its order), the true position without sensor noise."""
        if "noise" not in work:
            return q[:, :3]
        n = q.shape[0]
        est, last_v = work["estimate"][:n], work["last_v"][:n]
        if tick:
            step = v[:, :3] + last_v
            step *= self._half_dt
            est += step
        fix = q[:, :3] + work["noise"][:n, tick]
        fix -= est
        fix *= self._filter_gain
        est += fix
        last_v[:] = v[:, :3]
        return est

    def _finish(
        self,
        states: CopyStates,
        done: np.ndarray,
        tick: int,
        q: np.ndarray,
        v: np.ndarray,
        m: np.ndarray,
        settled: np.ndarray,
        broken: np.ndarray,
        hits: dict[int, tuple[int, int]],
        work: dict,
        out: dict,
    ) -> None:
        """Record the results of the slots whose action ends at this tick and save their states."""
        idx = np.flatnonzero(done)
        rows = work["orig"][idx]
        copies = self._flying[rows]
        unstable = broken[idx] | bad_rows(q[idx], v[idx])
        out["ticks"][rows] = tick
        out["unstable"][rows] = unstable
        out["settled"][rows] = settled[idx] & ~unstable
        out["pos"][rows] = q[idx, :3]
        out["measured"][rows] = m[idx]
        out["path"][rows] = work["path"][idx]
        for p, r in zip(idx.tolist(), rows.tolist(), strict=True):
            hit = hits.get(p)
            if hit is not None:
                out["other"][r] = hit[1]
        states.qpos[copies] = q[idx]
        states.qvel[copies] = v[idx]
        states.warm[copies] = [self.pool.warm(p) for p in idx.tolist()]
        states.integral[copies] = work["integral"][idx]
        if "estimate" in work:
            states.estimate[copies] = work["estimate"][idx]
        states.gust[copies] = work["gust"][idx]

    def _compact(self, done: np.ndarray, work: dict, broken: np.ndarray) -> None:
        """Move the flying slots beyond the new active range into the holes the finished left."""
        n = done.size
        n_new = n - int(done.sum())
        dst = np.flatnonzero(done[:n_new])
        src = np.flatnonzero(~done[n_new:]) + n_new
        for arr in work.values():
            arr[dst] = arr[src]
        broken[dst] = broken[src]
        broken[n_new:n] = False
        self.pool.compact(done)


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
        """BatchFlight.fly of `copies`, split over the lanes; their flights in order."""
        cuts = np.cumsum([0, *self.shares(copies.size)]).tolist()
        jobs = [
            (lane, slice(lo, hi))
            for lane, lo, hi in zip(self.lanes, cuts[:-1], cuts[1:], strict=True)
            if hi > lo
        ]

        def run(lane: BatchFlight, part: slice) -> list[Flight]:
            return lane.fly(
                states, copies[part], target[part], hold[part], starts[part], rngs, fresh_contacts
            )

        if self._executor is None or len(jobs) == 1:
            return [f for lane, part in jobs for f in run(lane, part)]
        futures = [self._executor.submit(run, lane, part) for lane, part in jobs[1:]]
        try:
            flights = run(*jobs[0])
        finally:
            rest = [future.result() for future in futures]  # all lanes end before an error leaves
        return flights + [f for part in rest for f in part]

    def close(self) -> None:
        """Stop the lanes' threads."""
        if self._executor is not None:
            self._executor.shutdown()
            self._executor = None
