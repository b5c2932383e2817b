"""The stochastic section of reproduce: its trials, a tiny real run end to end, its claims."""

import json
from dataclasses import replace

import pytest

from dronenav_mj.experiments import stochastic
from dronenav_mj.experiments.reproduce import PROFILES, build_trials, reproduce
from dronenav_mj.experiments.stochastic import Setting, StochasticSpec
from dronenav_mj.maps import load_map, random_movers

TINY = StochasticSpec(
    seeds=2,
    episodes=12,
    eval_every=6,
    eval_episodes=3,
    physics_episodes=2,
    max_steps=10,
    settings=(Setting("movers", "random:5:0.2:3:1"), Setting("slip", "physics5", 0.2)),
)
TINY_PROFILE = replace(PROFILES["stochastic"], name="stochastic-test", stochastic=TINY)


def test_paper10_movers_is_the_generic_draw_of_paper10():
    drawn = random_movers(load_map("paper10"), 3, 0)
    grid = load_map("paper10-movers")
    assert grid == drawn and len(grid.movers) == 3


def test_the_section_runs_every_algorithm_on_equal_terms():
    trials = [t for t in build_trials(PROFILES["full"]) if t.tags["group"] == "stochastic"]
    spec = PROFILES["full"].stochastic
    assert build_trials(PROFILES["stochastic"]) == trials
    assert len(trials) == len(spec.algos) * len(spec.settings) * spec.seeds == 280
    assert (spec.episodes, spec.eval_every) == (PROFILES["full"].episodes, 50) == (2000, 50)
    assert {(t.run["episodes"], t.run["obs_mode"], t.eval_every) for t in trials} == {
        (spec.episodes, "relative", spec.eval_every)
    }
    for setting in spec.settings:
        runs = [t for t in trials if t.tags["setting"] == setting.name]
        assert {t.run["map"] for t in runs} == {setting.map}
        assert {t.run["env"].get("slip", 0.0) for t in runs} == {setting.slip}
        assert {t.run["env"]["max_episode_steps"] for t in runs} == {spec.max_steps}
        assert {(t.tags["algo"], t.tags["seed"]) for t in runs} == {
            (a, s) for a in spec.algos for s in range(spec.seeds)
        }
    assert {e.name for e in trials[0].evals} == {"grid", "physics"}
    assert all(e.seeded for t in trials for e in t.evals)


@pytest.mark.parametrize(
    "field,value",
    [("seeds", 0), ("episodes", True), ("physics_episodes", 9), ("max_steps", -1)],
)
def test_a_bad_spec_is_one_line(field, value):
    with pytest.raises(ValueError, match=field):
        replace(TINY, **{field: value})


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sto") / "run"
    payload = reproduce(TINY_PROFILE, out, workers=1, progress=False, video=False)
    return out, payload


def test_a_tiny_section_trains_evaluates_and_reports(tiny_run):
    out, payload = tiny_run
    assert payload["errors"] == []
    results = json.loads((out / "results.json").read_text())
    assert results["tables"]["main"] == {} and results["claims"] == {}
    section = results["stochastic"]
    assert set(section) == {"tables", "claims", "agreement"}
    assert set(section["tables"]) == {
        f"{s.name}|{a}" for s in TINY.settings for a in stochastic.ALGOS
    }
    for row in section["tables"].values():
        assert row["runs"] == TINY.seeds and row["agreement"][1] == TINY.seeds * 2
        assert 0.0 <= row["success"]["mean"] <= 1.0
    rows = [(c["claim"], c["setting"], c["metric"]) for c in section["claims"]]
    expected = [
        (text, setting, metric)
        for _, _, text in stochastic.COMPARISONS
        for metric, _, _ in stochastic.METRICS
        for setting in ("movers", "slip", "all")
    ]
    assert rows == expected
    assert all(
        c["verdict"] in ("holds", "does not hold", "inconclusive") for c in section["claims"]
    )
    agree = section["agreement"]
    assert agree["episodes"] == len(stochastic.ALGOS) * 2 * TINY.seeds * 2
    assert agree["agreed"] == agree["episodes"] - len(agree["differing"])
    report = (out / "report.md").read_text()
    assert "## Stochastic and non-stationary worlds" in report and "Head to head" not in report
    assert "(the phase added on mover maps)" in report and "(so the same slips)" in report
    assert (out / "figures" / "stochastic_intervals.png").is_file()


def test_the_evaluations_are_seeded_episode_by_episode(tiny_run):
    """Each grid episode i is reset with seed i: its outcomes are kept, one per episode, and the
    physics episodes are flown with the same seeds."""
    out, payload = tiny_run
    trial = next(t for t in payload["trials"] if t["tags"]["setting"] == "slip")
    grid, physics = trial["evals"]["grid"], trial["evals"]["physics"]
    assert len(grid["outcomes"]) == TINY.eval_episodes
    assert len(physics["outcomes"]) == TINY.physics_episodes
    assert all(o in ("success", "collision", "timeout", "unstable") for o, _ in grid["outcomes"])
    assert all(n <= TINY.max_steps for _, n in grid["outcomes"])


def test_lockstep_groups_give_the_same_section(tiny_run, tmp_path):
    """Q-learning and DQN train the section's seeds in lockstep; alone they give the same results."""
    out, payload = tiny_run
    alone = reproduce(
        TINY_PROFILE, tmp_path / "g1", workers=1, progress=False, video=False, group_size=1
    )
    assert alone["stochastic"] == payload["stochastic"]
