"""`dronenav-mj sweep FILE.toml`: every combination of algorithms × worlds × maps × seeds × overrides."""

from __future__ import annotations

import itertools
import sys
from pathlib import Path
from typing import Any

from dronenav_mj.experiments.runner import DEFAULT_GROUP_SIZE, EvalSpec, Trial, run_trials

SWEEP_KEYS = {
    "algos",
    "worlds",
    "maps",
    "seeds",
    "obs",
    "episodes",
    "overrides",
    "heldout",
    "eval_every",
}


def load_sweep(path: str | Path) -> dict[str, Any]:
    """Read and check a sweep TOML file (ValueError naming the file and the key)."""
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: sweep file not found")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: invalid TOML ({exc})") from None
    unknown = sorted(set(data) - SWEEP_KEYS)
    if unknown:
        raise ValueError(
            f"{path}: unknown key {unknown[0]!r} (known: {', '.join(sorted(SWEEP_KEYS))})"
        )
    spec = {
        "algos": data.get("algos", ["qlearning"]),
        "worlds": data.get("worlds", ["grid"]),
        "maps": data.get("maps", ["paper10"]),
        "seeds": data.get("seeds", [0]),
        "obs": data.get("obs", ["paper"]),
        "episodes": data.get("episodes", 500),
        "overrides": data.get("overrides", [[]]),
        "heldout": data.get("heldout", 10),
        "eval_every": data.get("eval_every", 0),
    }
    for key in ("algos", "worlds", "maps", "obs"):
        if (
            not isinstance(spec[key], list)
            or not spec[key]
            or not all(isinstance(v, str) for v in spec[key])
        ):
            raise ValueError(f"{path}: {key} must be a non-empty list of strings")
    seeds = spec["seeds"]
    if (
        not isinstance(seeds, list)
        or not seeds
        or not all(type(s) is int and s >= 0 for s in seeds)
    ):
        raise ValueError(f"{path}: seeds must be a non-empty list of non-negative integers")
    for key in ("episodes", "heldout", "eval_every"):
        v = spec[key]
        if type(v) is not int or v < (1 if key == "episodes" else 0):
            raise ValueError(
                f"{path}: {key} must be a {'positive' if key == 'episodes' else 'non-negative'} integer, got {v!r}"
            )
    ov = spec["overrides"]
    if (
        not isinstance(ov, list)
        or not ov
        or not all(isinstance(o, list) and all(isinstance(s, str) for s in o) for o in ov)
    ):
        raise ValueError(f"{path}: overrides must be a list of lists of 'key=value' strings")
    return spec


def sweep_trials(spec: dict[str, Any]) -> list[Trial]:
    """One trial per combination; a combination whose config is invalid still becomes a trial (it fails alone)."""
    from dronenav_mj.evaluate import heldout_pairs
    from dronenav_mj.maps import load_map
    from dronenav_mj.train import split_overrides

    trials = []
    combos = itertools.product(
        spec["algos"],
        spec["worlds"],
        spec["maps"],
        spec["obs"],
        enumerate(spec["overrides"]),
        spec["seeds"],
    )
    for algo, world, map_spec, obs, (vi, variant), seed in combos:
        name = f"{algo}-{world}-{map_spec.replace(':', '_').replace('/', '_')}-{obs}-v{vi}-s{seed}"
        run: dict[str, Any] = dict(
            algo=algo, world=world, map=map_spec, episodes=spec["episodes"], seed=seed, obs_mode=obs
        )
        evals = [EvalSpec("train_pair", world=world)]
        try:
            agent, reward, env = split_overrides(variant, world)
            run.update(agent=agent, reward=reward, env=env)
            if spec["heldout"]:
                pairs = heldout_pairs(load_map(map_spec), spec["heldout"])
                evals.append(
                    EvalSpec("heldout", world=world, pairs=[[list(s), list(g)] for s, g in pairs])
                )
        except ValueError as exc:
            run["invalid"] = str(exc)
        tags = dict(
            group="sweep",
            algo=algo,
            world=world,
            map=map_spec,
            obs=obs,
            variant=" ".join(variant),
            seed=seed,
        )
        trials.append(Trial(name, run, evals, spec["eval_every"], None, tags))
    return trials


def sweep_table(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Aggregate rows over seeds: mean ± std and IQM with CI of greedy success and path ratio."""
    from collections import defaultdict

    from dronenav_mj.experiments.claims import FAILED_PATH_RATIO
    from dronenav_mj.stats import describe

    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in results:
        if "error" in r:
            continue
        t = r["tags"]
        groups[(t["algo"], t["world"], t["map"], t["obs"], t["variant"])].append(r)
    rows = []
    for key in sorted(groups):
        runs = groups[key]
        succ = [r["evals"]["train_pair"]["success_rate"] for r in runs]
        ratio = [r["evals"]["train_pair"]["path_ratio"] or FAILED_PATH_RATIO for r in runs]
        row = dict(zip(("algo", "world", "map", "obs", "variant"), key))
        row.update(
            runs=len(runs),
            greedy_success=describe(succ),
            path_ratio=describe(ratio),
            train_return=describe([r["summary"]["mean_return"] for r in runs]),
        )
        if all("heldout" in r["evals"] for r in runs):
            row["heldout_success"] = describe([r["evals"]["heldout"]["success_rate"] for r in runs])
        rows.append(row)
    return rows


def run_sweep(
    path: str | Path,
    out: str | Path,
    backend: str = "local",
    workers: int = 1,
    address: str | None = None,
    progress: bool = True,
    group_size: int = DEFAULT_GROUP_SIZE,
) -> dict[str, Any]:
    """Run a sweep file into `out`: one directory per trial, then sweep.json and sweep.md.

    Trials that share shapes train in lockstep groups of up to `group_size`."""
    from dronenav_mj.agents.base import atomic_write_bytes
    from dronenav_mj.experiments.reproduce import _without_timing, machines
    from dronenav_mj.train import write_json

    spec = load_sweep(path)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a directory")
    trials = sweep_trials(spec)
    results = run_trials(
        trials, out / "trials", backend, workers, address, progress, group_size=group_size
    )
    table = sweep_table(results)
    errors = [{"name": r["name"], "error": r["error"]} for r in results if "error" in r]
    payload = {
        "spec": spec,
        "table": table,
        "errors": errors,
        "cpu": machines(results),
        "trials": [_without_timing(r) for r in results],
    }
    write_json(out / "sweep.json", payload)
    lines = [
        "| algo | world | map | obs | variant | runs | greedy success | path / A* | train return |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in table:
        g, p, tr = row["greedy_success"], row["path_ratio"], row["train_return"]
        lines.append(
            f"| {row['algo']} | {row['world']} | {row['map']} | {row['obs']} | {row['variant'] or '–'} | {row['runs']} | "
            f"{g['mean']:.2f} ± {g['std']:.2f} | {p['iqm']:.2f} [{p['iqm_lo']:.2f}, {p['iqm_hi']:.2f}] | {tr['mean']:.2f} |"
        )
    if errors:
        lines += ["", "Failed trials:"] + [f"- {e['name']}: {e['error']}" for e in errors]
    atomic_write_bytes(out / "sweep.md", ("\n".join(lines) + "\n").encode())
    return payload
