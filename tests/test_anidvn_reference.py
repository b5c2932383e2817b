"""The actor-critic family's numbers, frozen: short stochastic-section trials (movers and slip on a
6×6 map, curve evaluations, seeded greedy evaluations) give the metrics, final weights and
evaluations they gave when these references were stored, bit for bit. A change that speeds the
agents up must leave them so; one that means to change them must store new references here."""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
from pathlib import Path

import pytest
import torch

from dronenav_mj.experiments.runner import run_trial
from dronenav_mj.experiments.stochastic import Setting, StochasticSpec, build_trials

SPEC = StochasticSpec(
    seeds=1,
    episodes=40,
    eval_every=10,
    eval_episodes=3,
    physics_episodes=0,
    max_steps=30,
    settings=(Setting("tiny", "random:6:0.2:1:1", 0.1),),
    algos=("anidvn", "ac", "ac-ani", "ac-dvn"),
)
"""One mover on a 6×6 random map, slip 0.1, 40 episodes of at most 30 steps."""

REFERENCE = {
    # trial: (env steps, metrics.csv without wall_s, final weights, evaluations) as sha256[:16]
    "sto-tiny-anidvn-s0": (397, "7c7a8ba51030bbab", "69c21f23f2124d36", "39d7f50fe45bd944"),
    "sto-tiny-ac-s0": (359, "da7bb6d01448f0ef", "e28dcc2a26a93039", "6d7ea1f13252023c"),
    "sto-tiny-ac-ani-s0": (324, "a3e0e78f22bb9c87", "17aa50612332f5dc", "39d7f50fe45bd944"),
    "sto-tiny-ac-dvn-s0": (416, "e25e6028b5cfd767", "13122d72e18a573a", "39d7f50fe45bd944"),
}
"""Stored from the code before the acting and update fast paths (anidvn.py) were written."""


@pytest.fixture(autouse=True, scope="module")
def restore_torch_threads():
    """run_trial trains on one thread, as a worker does; the other test files keep theirs."""
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:16]


def fingerprint(result: dict, run_dir: Path) -> tuple[int, str, str, str]:
    """(env steps, metrics digest without the wall clock, weights digest, evaluations digest)."""
    rows = list(csv.DictReader(io.StringIO((run_dir / "metrics.csv").read_text())))
    for row in rows:
        row.pop("wall_s")
    state = torch.load(run_dir / "agent.pt", weights_only=True)
    weights = hashlib.sha256()
    for part in ("actor", "critic", "gate"):
        for key, value in sorted((state[part] or {}).items()):
            weights.update(key.encode())
            weights.update(value.numpy().tobytes())
    return (
        int(rows[-1]["env_steps"]),
        _digest(json.dumps(rows).encode()),
        weights.hexdigest()[:16],
        _digest(json.dumps(result["evals"], sort_keys=True).encode()),
    )


@pytest.mark.parametrize("trial", build_trials(SPEC), ids=lambda t: t.tags["algo"])
def test_trial_equals_stored_reference(trial, tmp_path):
    result = run_trial(trial.to_dict(), str(tmp_path))
    assert "error" not in result, result.get("error")
    assert fingerprint(result, tmp_path / trial.name) == REFERENCE[trial.name]


def test_fingerprint_tells_seeds_apart(tmp_path):
    """The references can fail: another seed of the same trial has other digests throughout."""
    trial = build_trials(SPEC)[0]
    other = dataclasses.replace(trial, run=dict(trial.run, seed=1))
    result = run_trial(other.to_dict(), str(tmp_path))
    got = fingerprint(result, tmp_path / trial.name)
    assert all(a != b for a, b in zip(got[1:3], REFERENCE[trial.name][1:3]))
