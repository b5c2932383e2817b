"""scripts/agreement_trace.py: a trained run's seeded episodes in both worlds, step by step."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

from dronenav_mj.train import RunConfig, train_run

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "agreement_trace.py"
spec = importlib.util.spec_from_file_location("agreement_trace", SCRIPT)
agreement_trace = importlib.util.module_from_spec(spec)
spec.loader.exec_module(agreement_trace)


def test_a_tabular_policy_on_a_slippery_map_parts_nowhere(tmp_path, capsys):
    """Q-learning keys on cells, so the measured position cannot tip it: with the same seeded
    slips in both worlds every episode matches step by step."""
    cfg = RunConfig.from_dict(
        dict(
            algo="qlearning",
            map="physics5",
            episodes=40,
            seed=0,
            env={"slip": 0.3, "max_episode_steps": 8},
        )
    )
    train_run(cfg, tmp_path / "run", progress=False, tensorboard=False)
    out = tmp_path / "trace.json"
    args = [str(tmp_path / "run"), "--episodes", "0-2", "--json", str(out)]
    assert agreement_trace.main(args) == 0
    rows = json.loads(out.read_text())["episodes"]
    assert [r["episode"] for r in rows] == [0, 1, 2]
    for row in rows:
        assert row["grid"] == row["physics"] and row["first_difference"] is None
        assert row["slipped_steps"][0] == row["slipped_steps"][1]
    assert any(row["slipped_steps"][0] for row in rows)  # the slips were there to agree on
    assert len(capsys.readouterr().out.splitlines()) == 3


def test_a_missing_run_is_one_line(tmp_path, capsys):
    assert agreement_trace.main([str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "run directory not found" in err
