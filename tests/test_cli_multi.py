"""`dronenav-mj multi train|eval|video`: ordinary run directories, both worlds, one-line errors."""

from __future__ import annotations

import json

import pytest
import torch

from dronenav_mj.cli import main

TRAIN = [
    "multi", "train", "--map", "physics5", "--agents", "2", "--scen", "random:0",
    "--algo", "qlearning", "--independent", "--episodes", "600", "--copies", "4",
    "--max-steps", "30",
]  # fmt: skip


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "iql"
    assert main([*TRAIN, "--out", str(out)]) == 0
    return out


def test_train_writes_a_run_that_eval_flies_in_both_worlds(run, capsys):
    assert {p.name for p in run.iterdir()} == {
        "config.json", "metrics.csv", "summary.json", "agent_0.pt", "agent_1.pt",
    }  # fmt: skip
    torch.load(run / "agent_1.pt", weights_only=True)
    assert json.loads((run / "config.json").read_text())["shared"] is False
    capsys.readouterr()
    results = {}
    for world in ("grid", "physics"):
        assert main(["multi", "eval", str(run), "--world", world]) == 0
        results[world] = json.loads(capsys.readouterr().out)
    assert results["grid"]["success_rate"] == results["physics"]["success_rate"] == 1.0
    assert results["grid"]["episodes"] == results["physics"]["episodes"]
    soc = results["grid"]["episodes"][0]["sum_of_costs"]
    assert soc >= results["grid"]["optimum"]["sum_of_costs"] == 7


def test_video_of_a_run_and_of_the_cbs_plan(run, tmp_path, capsys):
    small = ["--size", "64x48", "--fps", "5"]
    assert main(["multi", "video", str(run), "--out", str(tmp_path / "run.gif"), *small]) == 0
    cbs = ["--policy", "cbs", "--map", "physics5", "--agents", "2", "--scen", "random:0"]
    assert main(["multi", "video", *cbs, "--out", str(tmp_path / "cbs.gif"), *small]) == 0
    assert (tmp_path / "run.gif").stat().st_size > 0 and (tmp_path / "cbs.gif").stat().st_size > 0
    assert "frames" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, message",
    [
        (["--algo", "nope"], "unknown algo 'nope'"),
        (["--set", "nope=1", "--algo", "dqn", "--independent"], "unknown key 'nope'"),
        (["--agents", "3", "--scen", "missing.scen"], "is not a file"),
        (["--map", "random3d:5:3:0.1:0"], "3D maps are not supported with several drones"),
    ],
)
def test_bad_training_input_is_one_line_and_writes_nothing(tmp_path, capsys, args, message):
    out = tmp_path / "bad"
    assert main([*TRAIN, *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and "Traceback" not in err[0]
    assert list(tmp_path.iterdir()) == []


def test_bad_eval_and_video_input_is_one_line(run, tmp_path, capsys):
    cases = [
        (["multi", "eval", str(tmp_path)], "not a multi-drone run directory"),
        (["multi", "video", str(run), "--out", str(tmp_path / "x.avi")], "must end in .mp4"),
        (["multi", "video", "--out", str(tmp_path / "x.mp4")], "RUN_DIR or --policy cbs"),
        ([*TRAIN, "--out", str(run)], "already exists"),
    ]
    for args, message in cases:
        assert main(args) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], args
