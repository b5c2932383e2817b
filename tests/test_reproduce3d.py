"""The 3D section of reproduce: Q-learning vs DQN on two 3D maps, its trials and a tiny real run."""

import json

from dronenav_mj.experiments.reproduce import PROFILES, THREE_D_TINY, build_trials, reproduce
from dronenav_mj.maps import load_map, optimal_length


def test_the_section_runs_qlearning_and_dqn_on_two_3d_maps_with_ten_seeds():
    spec = PROFILES["3d"].three_d
    trials = build_trials(PROFILES["3d"])
    assert [t for t in build_trials(PROFILES["full"]) if t.tags["group"] == "three_d"] == trials
    assert len(trials) == 2 * 2 * 10 == len({t.name for t in trials})
    assert {t.run["map"] for t in trials} == {"detour3d", "random3d:12:6:0.3:0"}
    assert {(t.tags["algo"], t.tags["seed"]) for t in trials} == {
        (a, s) for a in ("qlearning", "dqn") for s in range(10)
    }
    assert {(t.run["episodes"], t.run["obs_mode"]) for t in trials} == {(spec.episodes, "relative")}
    assert {e.name for e in trials[0].evals} == {"grid", "physics"}
    for setting in spec.settings:
        grid = load_map(setting.map)
        assert grid.height >= 4 and optimal_length(grid) < spec.max_steps


def test_detour3d_needs_the_climb():
    grid = load_map("detour3d")
    assert (grid.size, grid.height) == (8, 4)
    assert optimal_length(grid) == 15  # Manhattan 7: over the wall at layer 2


def test_a_tiny_3d_section_trains_evaluates_in_both_worlds_and_reports(tmp_path):
    out = tmp_path / "run"
    payload = reproduce("3d-tiny", out, workers=1, progress=False, video=False)
    assert payload["errors"] == []
    results = json.loads((out / "results.json").read_text())
    assert "stochastic" not in results
    section = results["three_d"]
    assert set(section["tables"]) == {"detour3d|qlearning", "detour3d|dqn"}
    for row in section["tables"].values():
        assert row["runs"] == THREE_D_TINY.seeds and row["agreement"][1] == THREE_D_TINY.seeds
    assert {c["claim"] for c in section["claims"]} == {"DQN beats tabular Q-learning"}
    assert {c["setting"] for c in section["claims"]} == {"detour3d", "all"}
    report = (out / "report.md").read_text()
    assert "## Three-dimensional navigation" in report and "Head to head" not in report
    for word in ("slip", "phase", "mover"):  # the shared section text says only what ran
        assert word not in report.lower()
    assert "1 seeded episode in the grid (reset with seed 0); flown again in MuJoCo" in report
    assert (out / "figures" / "three_d_intervals.png").is_file()
