"""The experiment: claims verdicts on synthetic results, a tiny reproduce end to end, worker independence."""

import json
import signal
import subprocess
import sys
import time
from dataclasses import replace

import pytest
from pausing import default_sigint

from dronenav_mj.experiments.claims import DOES_NOT_HOLD, HOLDS, INCONCLUSIVE, verdict
from dronenav_mj.experiments.report import grid_physics_disagreements
from dronenav_mj.experiments.reproduce import PROFILES, build_trials, reproduce
from dronenav_mj.experiments.runner import learning_curve

TEST_PROFILE = replace(
    PROFILES["tiny"],
    name="test",
    episodes=15,
    eval_every=5,
    heldout=2,
    other_maps=(),
    random_maps=0,
    physics_episodes=2,
    physics_eval_steps=4,
)


def test_verdict_holds_when_clearly_better():
    assert verdict([10, 11, 12, 13, 14], [1, 2, 3, 4, 5], higher_is_better=True)["verdict"] == HOLDS
    # lower is better: DQN needs fewer episodes
    assert verdict([100, 120, 110], [900, 950, 1000], higher_is_better=False)["verdict"] == HOLDS


def test_verdict_does_not_hold_when_worse_or_equal():
    assert verdict([1, 2, 3, 4, 5], [10, 11, 12, 13, 14], True)["verdict"] == DOES_NOT_HOLD
    equal = verdict([1.0, 1.0, 1.0], [1.0, 1.0, 1.0], True)
    assert equal["verdict"] == DOES_NOT_HOLD and equal["p_better"] == 0.5


def test_verdict_inconclusive_when_overlapping():
    assert verdict([1, 5, 9], [2, 4, 8], True)["verdict"] == INCONCLUSIVE
    assert verdict([], [1.0], True)["verdict"] == INCONCLUSIVE


def _world_result(name: str, group: str, grid: float, physics: float, wind: float) -> dict:
    evals = {
        w: {"success_rate": s, "mean_length": 22.0 if s else 400.0}
        for w, s in (("train_pair", grid), ("physics", physics), ("physics_wind", wind))
    }
    return {"name": name, "tags": {"group": group}, "evals": evals}


def test_grid_physics_disagreements_lists_only_runs_that_differ():
    results = [
        _world_result("same", "main", 1.0, 1.0, 1.0),
        _world_result("physics-loses", "main", 1.0, 0.0, 1.0),
        _world_result("wind-rescues", "main", 0.0, 0.0, 1.0),
        _world_result("not-main", "fair", 1.0, 0.0, 0.0),
        {"name": "no-physics", "tags": {"group": "main"}, "evals": {"train_pair": {}}},
        {"name": "failed", "tags": {"group": "main"}, "error": "boom"},
    ]
    rows = grid_physics_disagreements(results)
    assert [r["name"] for r in rows] == ["physics-loses", "wind-rescues"]
    assert rows[0]["physics"] == {"success_rate": 0.0, "mean_length": 400.0}


def test_learning_curve_solved_means_every_later_evaluation_succeeds():
    evals = [
        (10, 100, 0.1, False),
        (20, 200, 0.2, True),
        (30, 300, 0.3, False),
        (40, 400, 0.4, True),
        (50, 500, 0.5, True),
    ]
    curve = learning_curve(evals)
    assert curve["episodes_to_solve"] == 40 and curve["steps_to_solve"] == 400
    assert learning_curve([(10, 1, 0.1, False)])["solved"] is False


def test_trials_are_equal_terms():
    trials = build_trials(PROFILES["quick"])
    main = [
        t for t in trials if t.tags["group"] == "main" and t.tags["algo"] in ("qlearning", "dqn")
    ]
    budgets = {(t.run["episodes"], t.run["map"]) for t in main}
    assert len(budgets) == 1
    seeds = {
        a: sorted(t.tags["seed"] for t in main if t.tags["algo"] == a and t.tags["obs"] == "paper")
        for a in ("qlearning", "dqn")
    }
    assert seeds["qlearning"] == seeds["dqn"] == [0, 1, 2]
    fair = [t for t in trials if t.tags["group"] == "fair"]
    heldout = {tuple(map(tuple, p)) for p in fair[0].evals[0].pairs}
    excluded = {tuple(map(tuple, p)) for p in fair[0].run["exclude_pairs"]}
    assert heldout <= excluded


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("repro")
    one = reproduce(TEST_PROFILE, root / "w1", workers=1, progress=False, video=False)
    two = reproduce(TEST_PROFILE, root / "w2", workers=2, progress=False, video=False)
    reproduce(TEST_PROFILE, root / "g1", workers=1, progress=False, video=False, group_size=1)
    return root, one, two


def test_tiny_reproduce_writes_every_file(tiny_runs):
    root, payload, _ = tiny_runs
    out = root / "w1"
    for name in ("report.md", "results.json", "timing.json"):
        assert (out / name).is_file()
    results = json.loads((out / "results.json").read_text())
    assert set(results) >= {"profile", "versions", "trials", "tables", "claims", "errors"}
    assert results["errors"] == []
    assert set(results["tables"]) == {"main", "fair", "random_maps", "physics", "family"}
    for obs in ("paper", "relative"):
        assert set(results["claims"][obs]) == {
            "convergence",
            "reward",
            "collisions",
            "paths",
            "generalization",
            "variance",
        }
        for claim in results["claims"][obs].values():
            assert claim["verdict"] in (HOLDS, DOES_NOT_HOLD, INCONCLUSIVE)
    trial = results["trials"][0]
    assert set(trial) >= {"name", "tags", "config", "summary", "curve", "evals"}
    (machine,) = results["cpu"]  # the machine, once; not in each trial
    assert machine["vendor"] and "mkl_cbwr_branch" in machine and "cpu" not in trial["summary"]
    assert (out / "runs" / trial["name"] / "metrics.csv").is_file()
    report = (out / "report.md").read_text()
    assert "## The paper's claims" in report and "Physics vs grid" in report


def test_results_do_not_depend_on_worker_count(tiny_runs):
    root, _, _ = tiny_runs
    a = json.loads((root / "w1" / "results.json").read_text())
    b = json.loads((root / "w2" / "results.json").read_text())
    assert a["trials"] == b["trials"]
    assert a["tables"] == b["tables"] and a["claims"] == b["claims"]


def test_results_do_not_depend_on_lockstep_groups(tiny_runs):
    """Trials trained in lockstep groups (the default) equal trials trained one by one."""
    root, _, _ = tiny_runs
    grouped = json.loads((root / "w1" / "results.json").read_text())
    alone = json.loads((root / "g1" / "results.json").read_text())
    assert grouped["trials"] == alone["trials"]
    assert grouped["tables"] == alone["tables"] and grouped["claims"] == alone["claims"]
    timing = json.loads((root / "w1" / "timing.json").read_text())
    assert timing["invocations"][0]["group_size"] > 1 and "sb3_wall_s" in timing


def test_group_killed_mid_training_reruns_to_the_same_results(tiny_runs, tmp_path):
    root, payload, _ = tiny_runs
    out = tmp_path / "killed"
    fields = {k: getattr(TEST_PROFILE, k) for k in TEST_PROFILE.__dataclass_fields__}
    script = (
        "import dronenav_mj.experiments.reproduce as r\n"
        f"p = r.Profile(**{fields!r})\n"
        f"r.reproduce(p, {str(out)!r}, progress=False, video=False)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stderr=subprocess.PIPE)
    try:
        _wait_for(proc, "runs/.*.partial/config.json", root=out)  # a group is training
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    finally:
        proc.kill()
        proc.wait()
    again = reproduce(TEST_PROFILE, out, workers=1, progress=False, video=False)
    assert again["trials"] == payload["trials"]


def test_rerun_skips_completed_trials(tiny_runs):
    root, _, _ = tiny_runs
    out = root / "w1"
    marker = next((out / "runs").iterdir()) / "result.json"
    before = marker.stat().st_mtime_ns
    first = json.loads((out / "timing.json").read_text())
    again = reproduce(TEST_PROFILE, out, workers=1, progress=False, video=False)
    assert marker.stat().st_mtime_ns == before
    assert again["trials"] == json.loads((out / "results.json").read_text())["trials"]
    timing = json.loads((out / "timing.json").read_text())
    assert timing["complete"] and timing["invocations"][:-1] == first["invocations"]
    assert timing["wall_s"] == pytest.approx(sum(i["wall_s"] for i in timing["invocations"]))
    assert first["invocations"][0]["trials_run"] == len(again["trials"])


def test_interim_report_covers_the_finished_trials(tiny_runs, tmp_path):
    import shutil

    root, payload, _ = tiny_runs
    with pytest.raises(ValueError, match="no finished trials"):
        reproduce(TEST_PROFILE, tmp_path / "empty", interim=True)
    first = payload["trials"][0]["name"]
    shutil.copytree(root / "w1" / "runs" / first, tmp_path / "part" / "runs" / first)
    interim = reproduce(TEST_PROFILE, tmp_path / "part", interim=True)
    assert interim["complete"] is False
    assert interim["trials_finished"] == 1 and interim["trials_total"] == len(payload["trials"])
    assert [t["name"] for t in interim["trials"]] == [first]
    report = (tmp_path / "part" / "report-interim.md").read_text()
    assert "Interim report: 1 of" in report and "Wall time not recorded" in report
    assert not (tmp_path / "part" / "report.md").exists()
    assert not (tmp_path / "part" / "results.json").exists()


def _slow_reproduce(out, heartbeat_s: float) -> subprocess.Popen:
    """A reproduce in a child process whose first trial trains (almost) forever."""
    script = (
        "from dataclasses import replace\n"
        "import dronenav_mj.experiments.reproduce as r\n"
        f"r.TIMING_HEARTBEAT_S = {heartbeat_s!r}\n"
        "p = replace(r.PROFILES['tiny'], name='slow', episodes=10**6, sb3=False)\n"
        f"r.reproduce(p, {str(out)!r}, progress=False, video=False, group_size=1)\n"
    )
    return subprocess.Popen(
        [sys.executable, "-c", script], stderr=subprocess.PIPE, preexec_fn=default_sigint
    )


def _wait_for(proc: subprocess.Popen, *patterns: str, root) -> float:
    """Wait until a file matching one of `patterns` exists under `root`; return when it was seen.

    An event, not a duration: the wait is as long as the child needs (the failsafe only ends
    a hung child's test)."""
    failsafe = time.monotonic() + 900
    while not any(next(root.glob(p), None) for p in patterns):
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < failsafe, f"{patterns} never appeared"
        time.sleep(0.05)
    return time.monotonic()


def test_timing_is_recorded_before_any_trial_finishes(tmp_path):
    out = tmp_path / "slow"
    proc = _slow_reproduce(out, 0.2)
    try:
        _wait_for(proc, "timing.json", root=out)
        timing = json.loads((out / "timing.json").read_text())
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    (this,) = timing["invocations"]
    assert timing["complete"] is False and this["trials_run"] == 0 and this["wall_s"] >= 0.2


def test_interrupted_invocation_records_its_wall_time(tmp_path):
    out = tmp_path / "interrupted"
    proc = _slow_reproduce(out, 3600.0)
    try:
        started = _wait_for(proc, "runs", root=out)  # the invocation's clock runs from before
        _wait_for(proc, "runs/.*.partial/checkpoint.pt", root=out)  # the first trial is training
        assert not (out / "timing.json").exists()  # no heartbeat has written it yet
        signalled = time.monotonic()
        proc.send_signal(signal.SIGINT)
        proc.wait()
    finally:
        proc.kill()
        proc.wait()
    (this,) = json.loads((out / "timing.json").read_text())["invocations"]
    assert this["wall_s"] >= signalled - started and this["trials_run"] == 0
