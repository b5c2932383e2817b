"""reproduce --sections: a profile's parts run apart, each timed on its own in timing.json."""

import json
import subprocess
import sys
from dataclasses import replace

import pytest
from test_experiments import TEST_PROFILE

from dronenav_mj.experiments.reproduce import (
    PROFILES,
    SECTION_WALL,
    build_trials,
    profile_sections,
    reproduce,
    section_of,
    with_sections,
)
from dronenav_mj.experiments.stochastic import Setting, StochasticSpec

SECTION_TINY = StochasticSpec(
    seeds=1,
    episodes=8,
    eval_every=4,
    eval_episodes=2,
    physics_episodes=1,
    max_steps=8,
    settings=(Setting("slip", "physics5", 0.2),),
    algos=("qlearning",),
)
PROFILE = replace(TEST_PROFILE, name="sections-test", seeds=1, episodes=10, stochastic=SECTION_TINY)


def test_every_trial_of_the_full_profile_has_one_section():
    full = PROFILES["full"]
    trials = build_trials(full)
    assert set(profile_sections(full)) >= {"paper", "stochastic", "3d", "multi", "sb3"}
    by_section = {}
    for t in trials:
        by_section.setdefault(section_of(t), []).append(t.name)
    for name in ("stochastic", "3d", "multi"):
        only = with_sections(full, (name,))
        assert [t.name for t in build_trials(only)] == by_section[name]
    assert [t.name for t in build_trials(with_sections(full, ("paper",)))] == by_section["paper"]


@pytest.mark.parametrize(
    "sections,message",
    [
        (("paper", "nope"), "unknown section 'nope'"),
        (("3d",), "the sections-test profile has no 3d section"),
        (("paper", "paper"), "named twice"),
    ],
)
def test_bad_sections_are_refused(sections, message):
    with pytest.raises(ValueError, match=message):
        with_sections(PROFILE, sections)


def test_sections_run_apart_and_are_timed_apart(tmp_path):
    out = tmp_path / "r"
    first = reproduce(PROFILE, out, progress=False, video=False, sections=("stochastic",))
    assert {section_of_name(t["name"]) for t in first["trials"]} == {"stochastic"}
    timing = json.loads((out / "timing.json").read_text())
    (one,) = timing["invocations"]
    assert one["stochastic_wall_s"] > 0 and one["wall_s"] == 0
    both = reproduce(PROFILE, out, progress=False, video=False)
    timing = json.loads((out / "timing.json").read_text())
    assert timing["invocations"][0] == one and len(timing["invocations"]) == 2
    for key in SECTION_WALL.values():
        assert timing[key] == pytest.approx(sum(i[key] for i in timing["invocations"]))
    assert timing["wall_s"] > 0 and timing["invocations"][1]["trials_run"] == len(both["trials"])
    stored = {t["name"]: t for t in first["trials"]}
    assert all(t == stored[t["name"]] for t in both["trials"] if t["name"] in stored)
    assert "the stochastic section" in (out / "report.md").read_text()


def section_of_name(name: str) -> str:
    (trial,) = [t for t in build_trials(PROFILE) if t.name == name]
    return section_of(trial)


def test_cli_bad_section_is_one_line(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "dronenav_mj", "reproduce", "--quick", "--sections", "paper,3d"]
        + ["--out", str(tmp_path / "x")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode != 0 and not (tmp_path / "x").exists()
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "no 3d section" in lines[0], proc.stderr
