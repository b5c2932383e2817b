"""The multi-drone section of `reproduce`: real training, both worlds, resume, the report."""

from __future__ import annotations

import json

import torch

from dronenav_mj.experiments.reproduce import PROFILES, build_trials, reproduce
from dronenav_mj.multi_run import load_multi_run


def test_full_profile_holds_the_multi_section() -> None:
    names = [t.name for t in build_trials(PROFILES["full"])]
    multi = [n for n in names if n.startswith("multi-")]
    assert len(multi) == 2 * 3 * 2 * 10  # maps x K x algorithms x seeds
    only = [t.name for t in build_trials(PROFILES["multi"])]
    assert only == multi


def test_multi_tiny_trains_flies_both_worlds_and_resumes(tmp_path) -> None:
    out = tmp_path / "repro"
    payload = reproduce("multi-tiny", out, progress=False, video=False)
    assert not payload["errors"]
    rows = {r["algo"]: r for r in payload["multi"]}
    assert set(rows) == {"iql", "shared-dqn"}
    iql = rows["iql"]
    # independent Q-learning learns the 2-drone physics5 scenario: both drones home, in both worlds
    assert iql["grid_success"] == 1.0 and iql["physics_success"] == 1.0
    assert iql["grid_soc_ratio"] >= 1.0 and iql["agree"] == 1.0
    run = out / "runs" / "multi-physics5-k2-iql-s0"
    assert {p.name for p in run.iterdir()} >= {
        "config.json",
        "metrics.csv",
        "summary.json",
        "agent_0.pt",
        "agent_1.pt",
    }
    torch.load(run / "agent_0.pt", weights_only=True)
    cfg, agents = load_multi_run(run)
    assert cfg.agents == 2 and len(agents) == 2 and agents[0] is not agents[1]
    report = (out / "report.md").read_text()
    assert "## Several drones" in report and "| `physics5` | 2 | iql |" in report
    first = (out / "results.json").read_text()
    stamp = (run / "result.json").stat().st_mtime_ns
    again = reproduce("multi-tiny", out, progress=False, video=False)
    assert (run / "result.json").stat().st_mtime_ns == stamp  # finished trials are skipped
    assert again["multi"] == payload["multi"]
    assert json.loads(first)["trials"] == json.loads((out / "results.json").read_text())["trials"]
