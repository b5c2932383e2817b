"""MuJoCo's C library for compiled loops: `mj_step` as a C function and live views of MjData.

The Python bindings hold each MjModel/MjData at a C address (`_address`); a numba function
calls `MJ_STEP(model_address, data_address)` without the GIL (an external symbol of the loaded
library, so that numba can cache the code that calls it). The scalar fields a loop reads
(`ncon`, `time`) have no numpy view in the bindings, so `scalar_views` makes them: one-element
arrays over the struct, at offsets found (and checked) once per process on a tiny model.

`mute_timers` stops MuJoCo's stage timers (`data.timer`) from reading the clock, which MuJoCo
4.x does some thirty times a step: on this project's VM that is a third of a single drone's
mj_step. It is a process-wide switch, off unless called; the physics is the same either way.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import mujoco
import numpy as np
from llvmlite import binding as llvm
from numba import cfunc, types

_LIBRARY = next(Path(mujoco.__file__).parent.glob("libmujoco.so*"), None)
if _LIBRARY is None:  # pragma: no cover - every mujoco wheel ships it beside the bindings
    raise ImportError(f"no libmujoco.so beside {mujoco.__file__}")
llvm.load_library_permanently(str(_LIBRARY))  # the bindings' own library: compiled code finds
# its symbols by name in the process image
MJ_STEP = types.ExternalFunction("mj_step", types.void(types.intp, types.intp))
"""void mj_step(const mjModel* m, mjData* d) for numba code, the addresses as integers: one
physics step, the C function the bindings' mj_step calls."""

_PROBE = """<mujoco><worldbody><geom type="plane" size="5 5 .1"/>
<body pos="0 0 .09"><freejoint/><geom size=".1"/></body>
<body pos="1 0 .09"><freejoint/><geom size=".1"/></body></worldbody></mujoco>"""
_SCAN = 2048
"""Bytes after the warning statistics searched for the scalars (ncon and time follow them)."""


def _struct_bytes(data: mujoco.MjData, start: int) -> bytes:
    return ctypes.string_at(data._address + start, _SCAN)


@functools.cache
def _offsets() -> tuple[int, int]:
    """Byte offsets of `ncon` (int32) and `time` (float64) in mjData, found on a probe model
    whose values differ across its datas, so that exactly one offset matches each."""
    model = mujoco.MjModel.from_xml_string(_PROBE)
    datas = []
    for lifted, t in ((2, 1234.5678), (1, -98.765), (0, 0.125)):  # 0, 1 and 2 contacts
        d = mujoco.MjData(model)
        for body in range(1, 1 + lifted):
            d.qpos[7 * (body - 1) + 2] = 1.0
        mujoco.mj_forward(model, d)
        d.time = t
        datas.append(d)
    start = datas[0].warning.number.ctypes.data - datas[0]._address
    start -= start % 8  # float64 fields are 8-aligned in the struct
    blobs = [_struct_bytes(d, start) for d in datas]
    ints = [np.frombuffer(b, dtype=np.int32) for b in blobs]
    floats = [np.frombuffer(b, dtype=np.float64) for b in blobs]
    # ncon is the first count after the statistics that matches (nisland, later, may match too)
    ncon = np.flatnonzero(np.all([a == d.ncon for a, d in zip(ints, datas)], axis=0))[:1]
    time = np.flatnonzero(np.all([a == d.time for a, d in zip(floats, datas)], axis=0))
    if [d.ncon for d in datas] != [0, 1, 2] or ncon.size != 1 or time.size != 1:
        raise RuntimeError(f"cannot locate ncon and time in mujoco {mujoco.__version__}'s mjData")
    return start + 4 * int(ncon[0]), start + 8 * int(time[0])


def scalar_views(data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """Live one-element views of `data.ncon` (int32) and `data.time` (float64)."""
    ncon, time = _offsets()
    n = np.ctypeslib.as_array((ctypes.c_int32 * 1).from_address(data._address + ncon))
    t = np.ctypeslib.as_array((ctypes.c_double * 1).from_address(data._address + time))
    return n, t


@cfunc(types.float64())
def _no_clock() -> float:
    """A clock that stands still: what MuJoCo's timers read when muted."""
    return 0.0


def mute_timers(mute: bool = True) -> None:
    """Mute (or, with False, restore) MuJoCo's stage timers for the whole process: with them
    muted, `data.timer[...].duration` stays 0 (the counts still run)."""
    mujoco.set_mjcb_time(_no_clock.ctypes if mute else None)
