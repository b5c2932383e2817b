"""Slots of batch models: where QuadNavVectorEnv's flying copies are simulated, packed low.

A slot is one world of a batch model (`sim.batch_scene`); all worlds are identical, so a slot is
only a place to simulate. The copies still flying occupy slots 0..n-1 across the models (k
worlds each); every other slot hovers, unmoving, at a parking pose and is never read. A model
with no flying copy is not stepped. A pool loads the copies' states into its slots and hands
its per-model views (`SlotPool.views`) to `sim.batch_kernel.fly_pool`, which steps, packs and
parks them; a pool is stepped by one thread, and `sim.batch_flight.Lanes` flies several pools on
threads of their own.
"""

from __future__ import annotations

import mujoco
import numpy as np

from dronenav_mj.sim.batch_kernel import BAD_VALUE, park
from dronenav_mj.sim.batch_scene import BatchScene
from dronenav_mj.sim.mjc import scalar_views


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


_VIEWS = ("qpos", "qvel", "warm", "ctrl", "xfrc", "mass", "inertia")
"""The per-world arrays of Slots that fly_pool takes, in its order."""
MIN_TUPLE = 8
"""fly_pool is compiled once per length of its tuples of views, so they are padded."""


def _padded(arrays: list[np.ndarray]) -> tuple[np.ndarray, ...]:
    """`arrays` as a tuple padded with its last array to a power of two >= MIN_TUPLE entries
    (fly_pool reads only the first len(arrays)): one compilation serves every pool size up to it.
    Typed lists would need none, but cost fly_pool a fifth of its speed."""
    size = MIN_TUPLE
    while size < len(arrays):
        size *= 2
    return tuple(arrays) + (arrays[-1],) * (size - len(arrays))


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
        slots = self.slots
        mocap = [s.mocap if s.mocap is not None else np.zeros((k, 0, 3)) for s in slots]
        self.views = (
            np.array([s.model._address for s in slots], dtype=np.int64),
            np.array([s.data._address for s in slots], dtype=np.int64),
            *(_padded([getattr(s, name) for s in slots]) for name in _VIEWS),
            _padded(mocap),
            _padded([scalar_views(s.data)[0] for s in slots]),
            _padded([s.warnings for s in slots]),
        )
        """sim.batch_kernel.fly_pool's first arguments: the models' and datas' addresses and,
        one array per model, the views of what it reads and writes (tuples padded as
        `_padded` says)."""
        self.warned = np.zeros((len(slots), self.slots[0].warnings.size), dtype=np.int32)
        """Each model's warning counts when it was loaded or last stepped."""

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
            park(*self.views[2:9], c, m, self.park_qpos, self.hover_ctrl, self.mass0, self.inertia0)
            self.warned[c] = slots.warnings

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
