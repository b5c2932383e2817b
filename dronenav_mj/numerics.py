"""Kernel choices pinned so a run's numbers depend on its config and seed, and a record of them.

Torch's matrix products run in MKL, which picks its kernels by CPU at the first call (AVX-512
on a machine that has it, AVX2 or a vendor path elsewhere), and ATen's vectorized kernels pick
by CPU too. Different kernels round differently, and a DQN turns one flipped argmax into a
different run. `pin()` fixes both before the first kernel runs: MKL's conditional numerical
reproducibility branch COMPATIBLE (the one MKL documents as giving the same results on Intel
and non-Intel x86-64 CPUs) and ATen's AVX2 kernels, the same code on every CPU with AVX2. `environment()` is what a result records of the machine and the kernels
(the `cpu` key of summary.json and results.json).
"""

from __future__ import annotations

import ctypes
import os
import platform
import re
import sys
from functools import cache
from typing import Any

ATEN_CAPABILITY = "avx2"
"""ATen's vectorized kernels (ATEN_CPU_CAPABILITY); read by torch at its first dispatch."""
MKL_BRANCH = "COMPATIBLE"
"""MKL's conditional numerical reproducibility branch (as MKL_CBWR would set it)."""
OPT_OUT = "DRONENAV_MJ_NATIVE_KERNELS"
"""Set to 1 to let torch and MKL pick their own kernels (recorded as pinned: false)."""

_MKL_BRANCHES = {
    1: "OFF",
    2: "AUTO",
    3: "COMPATIBLE",
    4: "SSE2",
    6: "SSSE3",
    7: "SSE4_1",
    8: "SSE4_2",
    9: "AVX",
    10: "AVX2",
    12: "AVX512",
    14: "AVX512_E1",
    15: "AVX512_E2",
    16: "AVX512_E3",
    17: "AVX512_E4",
    18: "AVX2_E1",
    19: "AVX512_E5",
}
_SETTINGS = (
    "ATEN_CPU_CAPABILITY",
    "MKL_CBWR",
    "MKL_ENABLE_INSTRUCTIONS",
    "ONEDNN_MAX_CPU_ISA",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_CORETYPE",
    "NPY_DISABLE_CPU_FEATURES",
    OPT_OUT,
)


def pin() -> None:
    """Pin ATen's and MKL's kernels unless opted out (the package does it on import).

    Both read their setting at their first operation, so this works after `import torch` as
    long as torch has not computed anything yet; `environment()` reports the branch and
    capability actually in use, and `pinned` says whether they are the pinned ones.
    """
    if os.environ.get(OPT_OUT, "") not in ("", "0"):
        return
    if "avx2" in _cpu_info()["flags"]:  # torch would not refuse kernels the CPU cannot run
        os.environ["ATEN_CPU_CAPABILITY"] = ATEN_CAPABILITY
    os.environ["MKL_CBWR"] = MKL_BRANCH


@cache
def _torch_cpu_lib() -> ctypes.CDLL | None:
    try:
        import torch
    except ImportError:
        return None
    path = os.path.join(os.path.dirname(torch.__file__), "lib", "libtorch_cpu.so")
    try:
        return ctypes.CDLL(path)
    except OSError:
        return None


def _mkl_symbol(name: str) -> Any:
    lib = _torch_cpu_lib()
    fn = getattr(lib, name, None) if lib is not None else None
    if fn is not None:
        fn.argtypes = [ctypes.c_int] if "cbwr" in name and "auto" not in name else []
        fn.restype = ctypes.c_int
    return fn


@cache
def _cpu_info() -> dict[str, Any]:
    vendor = model = family = number = None
    flags: set[str] = set()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                key, _, value = line.partition(":")
                key, value = key.strip(), value.strip()
                if key == "vendor_id" and vendor is None:
                    vendor = value
                elif key == "model name" and model is None:
                    model = value
                elif key == "cpu family" and family is None:
                    family = value
                elif key == "model" and number is None:
                    number = value
                elif key == "flags" and not flags:
                    flags = set(value.split())
                if vendor and model and flags:
                    break
    except OSError:
        pass
    wanted = ("avx2", "fma", "avx512f", "avx512_bf16", "amx_tile")
    return {
        "vendor": vendor or platform.machine(),
        "model": model or platform.processor() or None,
        "family_model": f"{family}/{number}" if family and number else None,
        "flags": [f for f in wanted if f in flags],
    }


@cache
def _versions_from_torch_config() -> dict[str, str | None]:
    import torch

    show = torch.__config__.show()
    mkl = re.search(r"Math Kernel Library Version ([\d.]+)", show)
    onednn = re.search(r"MKL-DNN (v[^\s]+)", show)
    return {"mkl": mkl.group(1) if mkl else None, "onednn": onednn.group(1) if onednn else None}


def environment() -> dict[str, Any]:
    """What a run's numbers depend on beyond its config: CPU, kernels, their settings."""
    import numpy as np
    import torch

    branch = _mkl_symbol("mkl_serv_cbwr_get")
    auto = _mkl_symbol("mkl_serv_cbwr_get_auto_branch")
    capability = torch.backends.cpu.get_cpu_capability()
    mkl_branch = _MKL_BRANCHES.get(branch(1), str(branch(1))) if branch else None
    record: dict[str, Any] = {
        **_cpu_info(),
        "torch_cpu_capability": capability,
        "torch_threads": torch.get_num_threads(),
        **_versions_from_torch_config(),
        "mkl_cbwr_branch": mkl_branch,
        "mkl_auto_branch": _MKL_BRANCHES.get(auto(), str(auto())) if auto else None,
        "numpy_blas": _numpy_blas(np),
        "pinned": capability == ATEN_CAPABILITY.upper() and mkl_branch == MKL_BRANCH,
        "settings": {k: os.environ[k] for k in _SETTINGS if k in os.environ},
        "python": platform.python_version(),
        "numpy": np.__version__,
        "torch": torch.__version__,
        "platform": sys.platform,
    }
    return record


def _numpy_blas(np: Any) -> str | None:
    try:
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
    except (TypeError, KeyError, AttributeError):
        return None
    return f"{blas.get('name')} {blas.get('version')}".strip()
