"""The scalability section of reproduce: its trials, budgets, a tiny real run, report and figure."""

import json

import pytest

from dronenav_mj.cli import main
from dronenav_mj.experiments.reproduce import PROFILES, SCALING_TINY, build_trials, reproduce
from dronenav_mj.experiments.scaling import ScalingSpec
from dronenav_mj.maps import load_map


def test_the_section_is_sizes_x_protocols_x_learners_x_ten_seeds():
    spec = PROFILES["scaling"].scaling
    trials = build_trials(PROFILES["scaling"])
    assert [t for t in build_trials(PROFILES["full"]) if t.tags["group"] == "scaling"] == trials
    assert spec.sizes == (10, 20, 32, 48) and spec.density == 0.2 and spec.seeds == 10
    assert len(trials) == 4 * 2 * 3 * 10 == len({t.name for t in trials})
    for t in trials:
        n, s = t.tags["size"], t.tags["seed"]
        assert t.run["map"] == f"random:{n}:0.2:{200 + s}" and t.run["seed"] == s
        assert t.run["max_env_steps"] == spec.steps_per_cell * n * n == t.tags["budget"]
        assert t.run["env"] == {"max_episode_steps": spec.limit_per_side * n}
        heldout = next(e.pairs for e in t.evals if e.name == "heldout")
        assert len(heldout) == spec.heldout
        if t.tags["protocol"] == "random":
            grid = load_map(t.run["map"])
            own = [list(grid.start), list(grid.goal)]
            assert t.run["start_goal"] == "random" and own in t.run["exclude_pairs"]
            assert all(p in t.run["exclude_pairs"] for p in heldout)
            assert t.curve_pairs == heldout[: spec.curve_pairs]
        else:
            assert "start_goal" not in t.run and t.curve_pairs is None
    # ten seeds of one size, protocol and learner follow each other: one lockstep group
    assert [t.tags["seed"] for t in trials[:10]] == list(range(10))
    assert len({(t.tags["algo"], t.tags["protocol"], t.tags["size"]) for t in trials[:10]}) == 1
    assert {(t.tags["algo"], t.run["obs_mode"]) for t in trials} == {
        ("qlearning", "relative"),
        ("dqn-relative", "relative"),
        ("dqn-patch", "patch"),
    }


def test_a_tiny_scaling_section_trains_reports_and_draws(tmp_path):
    out = tmp_path / "run"
    payload = reproduce("scaling-tiny", out, workers=1, progress=False, video=False)
    assert payload["errors"] == []
    results = json.loads((out / "results.json").read_text())
    section = results["scaling"]
    runs = SCALING_TINY.seeds
    assert set(section["tables"]) == {
        f"{n}|{p}|{lr.label}"
        for n in SCALING_TINY.sizes
        for p in ("fixed", "random")
        for lr in SCALING_TINY.learners
    }
    trials = {t["name"]: t for t in results["trials"]}
    for t in trials.values():  # every run spent exactly its budget, evaluated by env steps
        budget = t["tags"]["budget"]
        assert t["summary"]["env_steps"] == budget
        full = json.loads((out / "runs" / t["name"] / "result.json").read_text())
        at = [e[1] for e in full["curve"]["evaluations"]]
        assert at[-1] == budget and at == sorted(set(at))
        assert len(at) <= SCALING_TINY.evaluations
        every = budget // SCALING_TINY.evaluations
        assert [s // every for s in at] == sorted(set(s // every for s in at))
    for key, row in section["tables"].items():
        n, protocol, label = key.split("|")
        assert row["runs"] == runs and row["budget"] == SCALING_TINY.budget(int(n))
        mine = [t for t in trials.values() if t["tags"]["algo"] == label]
        mine = [t for t in mine if (t["tags"]["size"], t["tags"]["protocol"]) == (int(n), protocol)]
        solved = [t for t in mine if t["curve"]["solved"]]
        assert row["solved"] == len(solved)
        steps = row["steps_to_solve"]
        assert steps["n"] == runs and steps["mean"] <= row["budget"] + 1
    # the table learns the tiny maps' own pair within its budget
    assert section["tables"]["5|fixed|qlearning"]["solved"] >= 1
    largest = max(SCALING_TINY.sizes)
    assert section["verdict"] and all(c["size"] == largest for c in section["verdict"])
    assert {(c["x"], c["protocol"], c["metric"]) for c in section["verdict"]} == {
        (x, p, m)
        for x in ("dqn-relative", "dqn-patch")
        for p, m in (
            ("fixed", "solved"),
            ("fixed", "steps_to_solve"),
            ("random", "heldout_success"),
            ("random", "steps_to_solve"),
        )
    }
    report = (out / "report.md").read_text()
    assert "## Scalability: random maps of growing size" in report
    assert "Head to head" not in report
    assert f"**{SCALING_TINY.steps_per_cell} · N² steps**" in report
    assert (out / "figures" / "scaling_cost.png").is_file()
    assert "![scaling_cost](figures/scaling_cost.png)" in report
    timing = json.loads((out / "timing.json").read_text())
    assert timing["scaling_wall_s"] > 0 and timing["wall_s"] == 0
    assert not list((out / "runs").glob("*/events.out.tfevents.*"))  # metrics.csv only


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"sizes": (10, 8)}, "sizes must increase"),
        ({"sizes": (3,)}, "sizes must be integers ≥ 4"),
        ({"steps_per_cell": 0}, "steps_per_cell must be a positive integer"),
        ({"curve_pairs": 30}, "curve_pairs must be at most heldout"),
        ({"protocols": ("both",)}, "protocols must be among"),
    ],
)
def test_bad_spec_is_one_line(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ScalingSpec(**kwargs)


def test_scaling_flag_is_the_profile(tmp_path, capsys):
    code = main(["reproduce", "--scaling", "--sections", "paper", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "the scaling profile has no paper section" in err
    assert len(err.splitlines()) == 1
