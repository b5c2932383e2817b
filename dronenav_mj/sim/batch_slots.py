"""Slots of batch models: where QuadNavVectorEnv's flying copies are simulated, packed low.

A slot is one world of a batch model (`sim.batch_scene`); all worlds are identical, so a slot is
only a place to simulate. The copies still flying occupy slots 0..n-1 across the models (k
worlds each); every other slot hovers, unmoving, at a parking pose and is never read. A model
with no flying copy is not stepped. A pool is stepped by one thread; `sim.batch_flight.Lanes`
flies several pools on threads of their own.
"""

from __future__ import annotations

import mujoco
import numpy as np

from dronenav_mj.sim.batch_scene import BatchScene

BAD_VALUE = 1e10
"""MuJoCo's mjMAXVAL: a state entry beyond it (or not finite) is a bad state."""


def bad_rows(qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """Rows with a NaN, infinite or huge (> BAD_VALUE) entry, MuJoCo's test of a bad state."""
    with np.errstate(invalid="ignore"):
        good = (np.abs(qpos) <= BAD_VALUE).all(axis=1) & (np.abs(qvel) <= BAD_VALUE).all(axis=1)
    return ~good


class SimClock:
    """MuJoCo's `data.time` after n physics steps from a reset, exactly (its repeated
    `time += timestep`), for any n."""

    def __init__(self, timestep: float) -> None:
        self.timestep = timestep
        self._times = np.zeros(1)

    def __call__(self, steps: np.ndarray) -> np.ndarray:
        need = int(steps.max(initial=0)) + 1
        if need > self._times.size:
            extra = max(need - self._times.size, self._times.size)
            chain = np.concatenate([self._times[-1:], np.full(extra, self.timestep)])
            self._times = np.concatenate([self._times, np.cumsum(chain)[1:]])
        return self._times[steps]


class Slots:
    """One batch model and its data, with (worlds, ...) views of every world's drone state."""

    def __init__(self, model: mujoco.MjModel, worlds: int, movers: int = 0) -> None:
        self.model = model
        self.data = d = mujoco.MjData(model)
        k = worlds
        self.mocap = d.mocap_pos.reshape(k, movers, 3) if movers else None
        """Each world's mover positions (world, mover, xyz)."""
        self.qpos = d.qpos.reshape(k, 7)
        self.qvel = d.qvel.reshape(k, 6)
        self.warm = d.qacc_warmstart.reshape(k, 6)
        self.ctrl = d.ctrl.reshape(k, 4)
        self.xfrc = d.xfrc_applied[1 : k + 1]
        self.mass = model.body_mass[1 : k + 1]
        self.inertia = model.body_inertia[1 : k + 1]
        self.warnings = d.warning.number
        self.warned = self.warnings.tobytes()


class SlotPool:
    """Every slot of the batch models, and the moves of drone states into, within and out of them."""

    def __init__(
        self,
        scene: BatchScene,
        models: list[mujoco.MjModel],
        park_qpos: np.ndarray,
        substeps: int,
    ) -> None:
        single = scene.single
        self.scene = scene
        self.k = k = scene.worlds
        self.slots = [Slots(m, k, scene.movers) for m in models]
        self.park_qpos = park_qpos
        self.substeps = substeps
        self.capacity = k * len(models)
        """Slots in all: the most copies this pool can fly at once."""
        self.hover_ctrl = single.hover_ctrl.copy()
        self.mass0 = float(single.model.body_mass[single.drone_body])
        self.inertia0 = single.model.body_inertia[single.drone_body].copy()
        s = k * len(models)
        self._qbuf = np.empty((s, 7))
        self._vbuf = np.empty((s, 6))

    def load(
        self,
        qpos: np.ndarray,
        qvel: np.ndarray,
        warm: np.ndarray,
        force: np.ndarray,
        mass: np.ndarray | None,
        inertia: np.ndarray | None,
    ) -> None:
        """Drone states (one row per copy) into slots 0..n-1; the rest of their models parked."""
        k = self.k
        n = qpos.shape[0]
        for c, lo in enumerate(range(0, -(-n // k) * k, k)):
            slots, hi = self.slots[c], min(n, lo + k)
            m = hi - lo
            slots.qpos[:m] = qpos[lo:hi]
            slots.qvel[:m] = qvel[lo:hi]
            slots.warm[:m] = warm[lo:hi]
            slots.xfrc[:m] = 0.0
            slots.xfrc[:m, :2] = force[lo:hi]
            if mass is not None and inertia is not None:
                slots.mass[:m] = mass[lo:hi]
                slots.inertia[:m] = inertia[lo:hi]
            self.park(slots, m)
            slots.warned = slots.warnings.tobytes()

    def park(self, slots: Slots, start: int) -> None:
        """Slots `start`.. of a model hover, unmoving, at the parking pose (never read)."""
        slots.qpos[start:] = self.park_qpos
        slots.qvel[start:] = 0.0
        slots.warm[start:] = 0.0
        slots.ctrl[start:] = self.hover_ctrl
        slots.xfrc[start:] = 0.0
        slots.mass[start:] = self.mass0
        slots.inertia[start:] = self.inertia0

    def gather(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """qpos (n, 7) and qvel (n, 6) of slots 0..n-1 (views when one model holds them all)."""
        k = self.k
        if n <= k:
            return self.slots[0].qpos[:n], self.slots[0].qvel[:n]
        used = -(-n // k)
        np.concatenate([s.qpos for s in self.slots[:used]], out=self._qbuf[: used * k])
        np.concatenate([s.qvel for s in self.slots[:used]], out=self._vbuf[: used * k])
        return self._qbuf[:n], self._vbuf[:n]

    def warm(self, slot: int) -> np.ndarray:
        """The solver warm start of one slot."""
        return self.slots[slot // self.k].warm[slot % self.k]

    def compact(self, done: np.ndarray) -> None:
        """Move flying slots from beyond the new active range into the holes the finished left."""
        k = self.k
        n = done.size
        n_new = n - int(done.sum())
        dst = np.flatnonzero(done[:n_new])
        src = np.flatnonzero(~done[n_new:]) + n_new
        for s, t in zip(src.tolist(), dst.tolist(), strict=True):
            a, i = self.slots[s // k], s % k
            z, j = self.slots[t // k], t % k
            z.qpos[j] = a.qpos[i]
            z.qvel[j] = a.qvel[i]
            z.warm[j] = a.warm[i]
            z.xfrc[j] = a.xfrc[i]
            z.mass[j] = a.mass[i]
            z.inertia[j] = a.inertia[i]
        # the slots freed beyond the active range hover out of the way until the flight ends
        for c in range(n_new // k, -(-n // k)):
            self.park(self.slots[c], max(0, n_new - c * k))

    def step(
        self,
        n: int,
        forces: np.ndarray,
        force: np.ndarray | None,
        movers: np.ndarray | None,
        broken: np.ndarray,
    ) -> None:
        """Motor forces (4, n), external forces (n, 2 or 3) and mover (x, y) into slots 0..n-1,
        one controller tick of physics; a model warning is charged to its slots that went bad
        (to all of them when none did)."""
        k = self.k
        for c, lo in enumerate(range(0, n, k)):
            slots, hi = self.slots[c], min(n, lo + k)
            slots.ctrl[: hi - lo] = forces[:, lo:hi].T
            if movers is not None:
                slots.mocap[: hi - lo, :, :2] = movers[lo:hi]  # type: ignore[index]
            if force is not None:
                slots.xfrc[: hi - lo, : force.shape[1]] = force[lo:hi]
        for slots in self.slots[: -(-n // k)]:  # mj_step releases the GIL while MuJoCo runs
            mujoco.mj_step(slots.model, slots.data, self.substeps)
        for c, lo in enumerate(range(0, n, k)):
            slots, hi = self.slots[c], min(n, lo + k)
            warnings = slots.warnings.tobytes()
            if warnings != slots.warned:
                slots.warned = warnings
                bad = bad_rows(slots.qpos[: hi - lo], slots.qvel[: hi - lo])
                broken[lo:hi] |= bad if bad.any() else True

    def contacts_of(self, n: int) -> dict[int, tuple[int, int]]:
        """{slot: (drone geom, other geom)} of flying slots 0..n-1 from their models' last step."""
        k = self.k
        hits: dict[int, tuple[int, int]] = {}
        for c, lo in enumerate(range(0, n, k)):
            slots = self.slots[c]
            if slots.data.ncon:
                for p, pair in self._contacts(slots, min(n, lo + k) - lo).items():
                    hits[lo + p] = pair
        return hits

    def probe(self, qpos: np.ndarray, movers: np.ndarray | None) -> list[tuple[int, int] | None]:
        """The contact of each pose (one row per copy) at rest, with the movers at (x, y)
        `movers` (mj_forward in model 0's slots)."""
        slots = self.slots[0]
        found: list[tuple[int, int] | None] = []
        for lo in range(0, qpos.shape[0], self.k):
            group = qpos[lo : lo + self.k]
            m = group.shape[0]
            slots.qpos[:m] = group
            slots.qpos[m:] = self.park_qpos
            slots.qvel[:] = 0.0
            if slots.mocap is not None and movers is not None:
                slots.mocap[:, :, :2] = movers
            mujoco.mj_forward(slots.model, slots.data)
            hits = self._contacts(slots, m)
            found.extend(hits.get(j) for j in range(m))
        return found

    def _contacts(self, slots: Slots, m: int) -> dict[int, tuple[int, int]]:
        """{slot: (drone geom, other geom)} of a model's first m slots, as single-scene geom
        ids; a pillar is preferred, as QuadNavEnv prefers it."""
        world, single = self.scene.geom_world, self.scene.single_geom
        pillars = self.scene.single.pillar_cells
        found: dict[int, tuple[int, int]] = {}
        d = slots.data
        if not d.ncon:
            return found
        for g1, g2 in d.contact.geom[: d.ncon].tolist():
            w1, w2 = int(world[g1]), int(world[g2])
            if w1 >= 0:
                w, pair = w1, (int(single[g1]), int(single[g2]))
            elif w2 >= 0:
                w, pair = w2, (int(single[g2]), int(single[g1]))
            else:
                continue
            if w >= m:
                continue
            prev = found.get(w)
            if prev is None or (prev[1] not in pillars and pair[1] in pillars):
                found[w] = pair
        return found
