"""The benchmark and robustness scripts still run (tiny budgets) and write parseable JSON."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"

CASES = {
    "bench_grid.py": ["--steps", "200"],
    "bench_physics.py": ["--seconds", "0.4", "--slices", "2"],
    "bench_peers.py": ["--seconds", "0.2"],
    "bench_scale.py": ["--seconds", "0.05", "--sections", "vector_grid", "batched_physics"],
    "soak.py": ["--actions", "20"],
    "robustness.py": ["--only", "nominal", "--episodes", "1"],
    "bench_mapf.py": ["--tiny", "3", "--agents", "2", "--scenarios", "1", "--maps", "open10"],
    "mover_agreement.py": ["--maps", "1", "--sequences", "2", "--length", "5", "--size", "5"],
    "multi_agreement.py": [
        "--maps",
        "physics5",
        "--agents",
        "2",
        "--scenarios",
        "1",
        "--sequences",
        "1",
        "--steps",
        "5",
    ],
    "slip_optimum.py": ["--map", "physics5", "--slip", "0", "0.2", "--horizon", "30"],
    "bench_train.py": ["--episodes", "2", "--ks", "1,10,30", "--threads", "1"],
    "stochastic_pilot.py": ["--algo", "dqn", "--setting", "slip0.1", "--seeds", "2"]
    + ["--episodes", "4", "--at", "2,4"],
    "bench_ac_phases.py": ["--algo", "ac-dvn", "--episodes", "4", "--eval-every", "2"],
}


@pytest.mark.parametrize("script", sorted(CASES))
def test_script_runs_and_writes_json(tmp_path: Path, script: str) -> None:
    out = tmp_path / "figures.json"
    proc = subprocess.run(
        [sys.executable, str(SCRIPTS / script), *CASES[script], "--json", str(out)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip()
    figures = json.loads(out.read_text())
    assert isinstance(figures, dict) and figures
    if script == "bench_train.py":
        assert set(figures["lockstep_steps_per_s"]) == {"1", "10", "30"}
        assert figures["speedup_k30"] > 0 and figures["single_steps_per_s"] > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figures.json"]
    if script == "stochastic_pilot.py":  # each seed evaluated at episodes 2 and 4
        assert sorted((e["trial"], e["episode"]) for e in figures["evals"]) == [
            (f"sto-slip0.1-dqn-s{s}", e) for s in (0, 1) for e in (2, 4)
        ]
    if script == "bench_ac_phases.py":  # the phases of the loop, the evaluations timed
        phases = figures["phases"]
        assert {"update", "train:act", "train:env.step", "curve_eval(hook)"} <= set(phases)
        assert phases["train:act"]["calls"] == figures["env_steps"]
        assert phases["final_eval:env.reset"]["calls"] == 20
    if script == "slip_optimum.py":  # certain without slips, less with them
        best = figures["best_success"]
        assert best["0.0"] == 1.0 and 0.0 < best["0.2"] < 1.0
    if script == "robustness.py":  # {condition: figures} of the A* oracle
        assert list(figures) == ["nominal"] and figures["nominal"]["success"] == 1.0
