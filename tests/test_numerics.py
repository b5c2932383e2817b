"""What a result depends on is recorded: the machine and the kernel settings, in summary.json."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import torch

from dronenav_mj.numerics import environment
from dronenav_mj.train import RunConfig, train_run

TINY = "....G\n.#.#.\n.#...\n...#.\nS....\n"


def test_summary_records_the_cpu_and_the_kernels(tmp_path: Path):
    (tmp_path / "tiny.txt").write_text(TINY)
    cfg = RunConfig(algo="dqn", map=str(tmp_path / "tiny.txt"), episodes=3, seed=0)
    train_run(cfg, tmp_path / "run", progress=False)
    record = json.loads((tmp_path / "run" / "summary.json").read_text())["cpu"]
    assert record == json.loads(json.dumps(environment()))
    assert record["vendor"] and record["model"]
    assert record["torch_cpu_capability"] in ("DEFAULT", "AVX2", "AVX512")
    assert record["mkl"] and record["mkl_cbwr_branch"]
    assert isinstance(record["settings"], dict) and isinstance(record["pinned"], bool)


def _npy_avx512() -> dict[str, str]:
    from numpy._core._multiarray_umath import __cpu_features__

    if not __cpu_features__.get("X86_V4"):
        return {}  # nothing to switch off on this machine
    return {"numpy-without-avx512": {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"}}


KERNEL_SETTINGS = {
    "as-set-up": {},
    "aten-default": {"ATEN_CPU_CAPABILITY": "default"},
    "aten-avx512": {"ATEN_CPU_CAPABILITY": "avx512"},
    "mkl-avx2": {"MKL_CBWR": "AVX2"},
    "mkl-avx512": {"MKL_CBWR": "AVX512"},
    "mkl-avx2-instructions": {"MKL_ENABLE_INSTRUCTIONS": "AVX2"},
    "onednn-avx2": {"ONEDNN_MAX_CPU_ISA": "AVX2"},
    "openblas-prescott": {"OPENBLAS_CORETYPE": "Prescott"},
    "one-thread": {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"},
    "two-threads": {"OMP_NUM_THREADS": "2"},
    **_npy_avx512(),
}


def _train_under(tmp_path: Path, name: str, settings: dict[str, str]) -> tuple[list, bytes, dict]:
    """A tiny DQN training in a fresh process under `settings`: metrics, weights, cpu record."""
    (tmp_path / "tiny.txt").write_text(TINY)
    out = tmp_path / name
    env = {k: v for k, v in os.environ.items() if k not in KERNEL_SETTINGS_KEYS}
    env.update(settings)
    subprocess.run(
        [sys.executable, "-m", "dronenav_mj", "train", "--algo", "dqn", "--obs", "relative",
         "--map", str(tmp_path / "tiny.txt"), "--episodes", "40", "--seed", "1",
         "--set", "learning_starts=64", "--set", "batch_size=32", "--no-progress",
         "--out", str(out)],
        env=env, check=True, capture_output=True,
    )  # fmt: skip
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    metrics = [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]
    weights = torch.load(out / "agent.pt", weights_only=True)["online"]
    blob = b"".join(t.numpy().tobytes() for t in weights.values())
    return metrics, blob, json.loads((out / "summary.json").read_text())["cpu"]


KERNEL_SETTINGS_KEYS = {k for s in KERNEL_SETTINGS.values() for k in s} | {
    "DRONENAV_MJ_NATIVE_KERNELS"
}


def test_training_numbers_do_not_depend_on_the_kernels_torch_and_numpy_would_pick(tmp_path):
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(2) as pool:
        runs = dict(
            zip(
                KERNEL_SETTINGS,
                pool.map(lambda kv: _train_under(tmp_path, *kv), KERNEL_SETTINGS.items()),
            )
        )
    metrics, weights, record = runs["as-set-up"]
    assert record["pinned"] and record["mkl_cbwr_branch"] == record["settings"]["MKL_CBWR"]
    assert float(metrics[-1]["loss"]) > 0  # it learned: updates ran
    for name, (m, w, _) in runs.items():
        assert (m, w) == (metrics, weights), f"{name} changed the training"


def test_the_check_would_see_a_kernel_change(tmp_path):
    native = {"DRONENAV_MJ_NATIVE_KERNELS": "1"}
    _, a, record = _train_under(tmp_path, "native", native)
    _, b, _ = _train_under(tmp_path, "compatible", {**native, "MKL_CBWR": "COMPATIBLE"})
    assert not record["pinned"] and a != b  # unpinned, another MKL branch rounds differently
