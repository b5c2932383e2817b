"""`dronenav-mj reproduce`: the paper's comparison on equal terms, the ablations, and the report."""

from __future__ import annotations

import json
import platform
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from dronenav_mj.experiments.multi import MultiSection, trial_specs
from dronenav_mj.experiments.runner import DEFAULT_GROUP_SIZE, EvalSpec, Trial, run_trials
from dronenav_mj.experiments.scaling import ScalingSpec
from dronenav_mj.experiments.stochastic import Setting, StochasticSpec

TIMING_HEARTBEAT_S = 60.0
"""Seconds between rewrites of timing.json while trials run."""

PHYSICS_MAP = "physics5"
"""Small map for training in the physics world (flying costs ~1 s of simulated time a move)."""


@dataclass(frozen=True, kw_only=True)
class Profile:
    """Budgets and seeds of one reproduction (frozen; PROFILES name every field)."""

    name: str
    """The profile's name (`--profile`)."""
    seeds: int
    """Seeds of every head-to-head trial."""
    episodes: int
    """Training episodes in the grid world."""
    eval_every: int
    """Episodes between the greedy evaluations of the learning curve."""
    heldout: int
    """Held-out start/goal pairs of the generalization evaluation."""
    other_maps: tuple[str, ...]
    """Further maps the main trials run on."""
    random_maps: int
    """Random maps of the random-map runs (0: none)."""
    physics_episodes: int
    """Training episodes in the physics world."""
    wind: float
    """Steady wind (N) of the disturbance ablation."""
    gust: float
    """Gust std (N) of the disturbance ablation."""
    family: bool = True
    """Whether the DQN/actor-critic family runs too."""
    family_seeds: int | None = None
    """Seeds of the family trials (None: `seeds`)."""
    sb3: bool = True
    """Whether the Stable-Baselines3 DQN reference row runs."""
    map: str = "paper10"
    """The headline map."""
    physics_eval_steps: int = 0
    """Time limit of physics evaluations (0: the env's 4·N² default)."""
    fair_obs: tuple[str, ...] = ("paper", "relative")
    """Observations the fair generalization protocol (random training pairs) runs with."""
    random_obs: tuple[str, ...] = ("paper", "relative")
    """Observations of the random-map runs."""
    paper: bool = True
    """Whether the paper's sections run (head to head, fair, random maps, physics, family)."""
    stochastic: StochasticSpec | None = None
    """The stochastic, non-stationary section (experiments/stochastic.py; None: not run)."""
    multi: MultiSection | None = None
    """The multi-drone section (experiments/multi.py; None: not run)."""
    three_d: StochasticSpec | None = None
    """The 3D section: Q-learning vs DQN on two 3D maps (the stochastic section's machinery)."""
    scaling: ScalingSpec | None = None
    """The scalability section: random maps of growing size (experiments/scaling.py)."""


STOCHASTIC = StochasticSpec(
    seeds=10, episodes=2000, eval_every=50, eval_episodes=20, physics_episodes=5, max_steps=100
)
"""The stochastic section of `--profile stochastic` and `--full`: the full profile's budget
(at 500 episodes no run learned; at 1,000 only Q-learning on the mover map did, README)."""
THREE_D_SETTINGS = (Setting("detour3d", "detour3d"), Setting("random3d", "random3d:12:6:0.3:0"))
"""detour3d (8×8×4, A* 15 over a wall, Manhattan 7) and a random 12×12×6 map (seed 0)."""
THREE_D = StochasticSpec(
    seeds=10,
    episodes=500,
    eval_every=25,
    eval_episodes=1,
    physics_episodes=1,
    max_steps=200,
    settings=THREE_D_SETTINGS,
    algos=("qlearning", "dqn"),
    key="three_d",
    prefix="3d",
    title="Three-dimensional navigation",
    comparisons=(("dqn", "qlearning", "DQN beats tabular Q-learning"),),
)
"""The 3D section of `--profile 3d` and `--full`: fixed start and goal, so one greedy episode
per world is the whole evaluation."""
THREE_D_TINY = replace(
    THREE_D, seeds=2, episodes=30, eval_every=10, max_steps=40, settings=THREE_D_SETTINGS[:1]
)
"""A seconds-long 3D section (`--profile 3d-tiny`, the tests)."""
THREE_D_QUICK = replace(THREE_D, seeds=3)
"""The 3D section at the quick profile's budget (`--profile 3d-quick`: 3 seeds, 500 episodes)."""
MULTI = MultiSection()
"""The multi-drone section of `--profile multi` and `--full` (budgets in its defaults)."""
MULTI_TINY = MultiSection(
    maps=("physics5",),
    agents=(2,),
    seeds=1,
    episodes={"shared-dqn": 150, "iql": 600},
    max_episode_steps=30,
)
"""A seconds-long multi-drone section with real training (`--profile multi-tiny`, the tests)."""
SCALING = ScalingSpec()
"""The scalability section of `--profile scaling` (`--scaling`) and `--full`."""
SCALING_TINY = ScalingSpec(
    sizes=(5, 6), seeds=2, steps_per_cell=40, evaluations=10, heldout=3, curve_pairs=2
)
"""A seconds-long scalability section with real training (`--profile scaling-tiny`, the tests)."""
_SECTION_ONLY = dict(
    heldout=0,
    other_maps=(),
    random_maps=0,
    physics_episodes=0,
    wind=0.0,
    gust=0.0,
    family=False,
    sb3=False,
    paper=False,
)
"""The paper's fields of a profile that runs only a section."""


PROFILES = {
    "tiny": Profile(
        name="tiny",
        seeds=2,
        episodes=40,
        eval_every=20,
        heldout=3,
        other_maps=("random:5:0.2:101",),
        random_maps=1,
        physics_episodes=5,
        wind=0.5,
        gust=0.2,
        family=False,
        family_seeds=None,
        sb3=False,
        map="physics5",
        physics_eval_steps=12,
    ),
    "quick": Profile(
        name="quick",
        seeds=3,
        episodes=500,
        eval_every=25,
        heldout=20,
        other_maps=("random:10:0.2:101",),
        random_maps=0,
        physics_episodes=150,
        wind=0.5,
        gust=0.3,
        family=False,
        fair_obs=("relative",),
        random_obs=("relative",),
    ),
    "full": Profile(
        name="full",
        seeds=10,
        episodes=2000,
        eval_every=50,
        heldout=40,
        other_maps=("random:10:0.2:101", "random:10:0.2:102", "random:10:0.2:103"),
        random_maps=10,
        physics_episodes=600,
        wind=0.5,
        gust=0.3,
        family=True,
        family_seeds=3,
        stochastic=STOCHASTIC,
        multi=MULTI,
        three_d=THREE_D,
        scaling=SCALING,
    ),
    "stochastic": Profile(
        name="stochastic",
        seeds=STOCHASTIC.seeds,
        episodes=STOCHASTIC.episodes,
        eval_every=STOCHASTIC.eval_every,
        stochastic=STOCHASTIC,
        **_SECTION_ONLY,  # type: ignore[arg-type]
    ),
    **{
        name: Profile(
            name=name,
            seeds=section.seeds,
            episodes=max(section.episodes.values()),
            eval_every=0,
            multi=section,
            **_SECTION_ONLY,  # type: ignore[arg-type]
        )
        for name, section in (("multi", MULTI), ("multi-tiny", MULTI_TINY))
    },
    **{
        name: Profile(
            name=name,
            seeds=spec.seeds,
            episodes=spec.episodes,
            eval_every=spec.eval_every,
            three_d=spec,
            **_SECTION_ONLY,  # type: ignore[arg-type]
        )
        for name, spec in (("3d", THREE_D), ("3d-quick", THREE_D_QUICK), ("3d-tiny", THREE_D_TINY))
    },
    **{
        name: Profile(
            name=name,
            seeds=spec.seeds,
            episodes=spec.budget(max(spec.sizes)),
            eval_every=0,
            scaling=spec,
            **_SECTION_ONLY,  # type: ignore[arg-type]
        )
        for name, spec in (("scaling", SCALING), ("scaling-tiny", SCALING_TINY))
    },
}

SB3_MISSING = (
    "reproduce: stable_baselines3 is not installed; skipping the SB3 DQN reference trials "
    "(pip install 'dronenav-mj[sb3]' to run them)"
)

GRID_ALGOS = ("qlearning", "dqn")
FAMILY = (
    ("double-dqn", {}),
    ("dueling-dqn", {}),
    ("dqn-per", {"per": "true"}),
    ("dqn-nstep3", {"n_step": "3"}),
    ("anidvn", {}),
    ("ac", {}),
    ("ac-ani", {}),
    ("ac-dvn", {}),
)


def _pairs(pairs: list) -> list[list[list[int]]]:
    return [[list(s), list(g)] for s, g in pairs]


def build_trials(profile: Profile, with_algos: tuple[str, ...] = ()) -> list[Trial]:
    """Every trial of a reproduction, named for its directory.

    `with_algos` adds more algorithms (a plugin's, say) to the head-to-head: the same main and
    fair trials as Q-learning and DQN, same map, rewards, budget, seeds and evaluations (and
    to the stochastic section, beside its algorithms).
    """
    from dronenav_mj.agents.registry import REGISTRY, known_algos
    from dronenav_mj.experiments import stochastic

    for algo in with_algos:
        if algo in GRID_ALGOS or algo == "sb3-dqn":
            raise ValueError(f"--with-algo {algo}: already part of the reproduction")
        if algo not in known_algos():
            raise ValueError(f"--with-algo {algo}: unknown algo (known: {', '.join(REGISTRY)})")
    if len(set(with_algos)) != len(with_algos):
        raise ValueError("--with-algo: an algorithm is named twice")
    trials = []
    if profile.paper or profile.sb3:
        trials = [t for t in _paper_trials(profile, with_algos) if profile.paper or _is_sb3(t)]
    if profile.stochastic is not None:
        extra = tuple(a for a in with_algos if a not in profile.stochastic.algos)
        trials += stochastic.build_trials(profile.stochastic, extra)
    elif with_algos and not profile.paper:
        raise ValueError(f"--with-algo: the {profile.name} profile runs no head-to-head trials")
    if profile.multi is not None:
        trials += [Trial(name, run, tags=tags) for name, run, tags in trial_specs(profile.multi)]
    if profile.three_d is not None:
        trials += stochastic.build_trials(profile.three_d)
    if profile.scaling is not None:
        from dronenav_mj.experiments import scaling

        trials += scaling.build_trials(profile.scaling)
    return trials


def _paper_trials(profile: Profile, with_algos: tuple[str, ...]) -> list[Trial]:
    """The paper's sections: head to head, fair protocol, random maps, physics, family."""
    from dronenav_mj.agents.registry import REGISTRY

    head_to_head = (*GRID_ALGOS, *with_algos)
    from dronenav_mj.evaluate import heldout_pairs
    from dronenav_mj.maps import load_map

    map_name = profile.map
    grid = load_map(map_name)
    heldout = _pairs(heldout_pairs(grid, profile.heldout))
    limit = {"max_episode_steps": profile.physics_eval_steps} if profile.physics_eval_steps else {}
    wind_env = {"wind": profile.wind, "gust": profile.gust, **limit}
    common_evals = [
        EvalSpec("train_pair"),
        EvalSpec("heldout", pairs=heldout),
        *[EvalSpec(f"map:{m}", map=m) for m in profile.other_maps],
        EvalSpec("physics", world="physics", env=limit),
        EvalSpec("physics_wind", world="physics", env=wind_env, episodes=3),
    ]
    trials: list[Trial] = []
    seeds = range(profile.seeds)

    def add(name: str, run: dict, evals: list, tags: dict, curve: list | None = None) -> None:
        trials.append(Trial(name, run, evals, profile.eval_every, curve, tags))

    for obs in ("paper", "relative"):
        for algo in head_to_head:
            for s in seeds:
                run = dict(algo=algo, map=map_name, episodes=profile.episodes, seed=s, obs_mode=obs)
                tags = dict(group="main", algo=algo, obs=obs, seed=s)
                add(f"main-{algo}-{obs}-s{s}", run, common_evals, tags)
        if obs not in profile.fair_obs:
            continue
        for algo in head_to_head:
            for s in seeds:
                run = dict(
                    algo=algo,
                    map=map_name,
                    episodes=profile.episodes,
                    seed=s,
                    obs_mode=obs,
                    start_goal="random",
                    exclude_pairs=heldout + [[list(grid.start), list(grid.goal)]],
                )
                tags = dict(group="fair", algo=algo, obs=obs, seed=s)
                add(
                    f"fair-{algo}-{obs}-s{s}",
                    run,
                    [EvalSpec("heldout", pairs=heldout)],
                    tags,
                    heldout[:5],
                )
    if profile.sb3 and sb3_available():
        for s in seeds:
            run = dict(
                algo="sb3-dqn", map=map_name, episodes=profile.episodes, seed=s, obs_mode="relative"
            )
            tags = dict(group="main", algo="sb3-dqn", obs="relative", seed=s)
            add(f"main-sb3-dqn-relative-s{s}", run, common_evals[:2], tags)
    for m in range(profile.random_maps):
        spec = f"random:{grid.size}:0.2:{200 + m}"
        for algo in GRID_ALGOS:
            for obs in profile.random_obs:
                run = dict(algo=algo, map=spec, episodes=profile.episodes, seed=m, obs_mode=obs)
                tags = dict(group="random", algo=algo, obs=obs, seed=m, map=spec)
                add(f"random{m}-{algo}-{obs}", run, [EvalSpec("train_pair")], tags)
    for world in ("grid", "physics"):
        for s in seeds:
            run = dict(
                algo="qlearning",
                world=world,
                map=PHYSICS_MAP,
                episodes=profile.physics_episodes,
                seed=s,
                obs_mode="paper",
                agent={"epsilon_decay_episodes": str(max(1, profile.physics_episodes // 2))},
            )
            evals = [
                EvalSpec("train_pair"),
                EvalSpec("physics", world="physics", env=limit),
                EvalSpec("physics_wind", world="physics", env=wind_env, episodes=3),
            ]
            tags = dict(group="physics", algo="qlearning", obs="paper", seed=s, trained_in=world)
            add(f"phys-qlearning-{world}-s{s}", run, evals, tags)
    if profile.family:
        fam_seeds = range(profile.family_seeds or profile.seeds)
        for label, overrides in FAMILY:
            algo = label if label in REGISTRY else "dqn"
            if label not in REGISTRY and not overrides:
                continue
            for s in fam_seeds:
                run = dict(
                    algo=algo,
                    map=map_name,
                    episodes=profile.episodes,
                    seed=s,
                    obs_mode="relative",
                    agent=overrides,
                )
                tags = dict(group="family", algo=label, obs="relative", seed=s)
                add(f"family-{label}-s{s}", run, common_evals[:2], tags)
    return trials


def sb3_available() -> bool:
    """Whether Stable-Baselines3 (the `sb3` extra) can be imported."""
    import importlib.util

    try:
        return importlib.util.find_spec("stable_baselines3") is not None
    except ValueError:  # present in sys.modules without a spec
        return False


def reproduce(
    profile_name: str | Profile,
    out: str | Path,
    workers: int = 1,
    backend: str = "local",
    address: str | None = None,
    progress: bool = True,
    video: bool = True,
    interim: bool = False,
    with_algos: tuple[str, ...] = (),
    group_size: int = DEFAULT_GROUP_SIZE,
    sb3: bool = True,
    sections: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Run (or resume) a reproduction into `out`; write results.json, timing.json and report.md.

    Trials that share shapes train in lockstep groups of up to `group_size`. The sections
    (SECTIONS; `sections=None`: all the profile has) run one after the other, each timed on
    its own in timing.json (SECTION_WALL; the SB3 reference last); `sb3=False` leaves the
    SB3 reference out. `interim=True` runs nothing: it reports the trials finished so far as
    report-interim.md and results-interim.json (for a long run that is still going or was
    interrupted).
    """
    from dronenav_mj.experiments.report import write_report
    from dronenav_mj.train import write_json

    if isinstance(profile_name, Profile):
        profile = profile_name
    elif profile_name in PROFILES:
        profile = PROFILES[profile_name]
    else:
        raise ValueError(f"unknown profile {profile_name!r} (choose from {', '.join(PROFILES)})")
    if sections is not None:
        profile = with_sections(profile, sections)
    if not sb3:
        profile = replace(profile, sb3=False)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a directory")
    trials = build_trials(profile, tuple(with_algos))
    if profile.sb3 and not sb3_available():
        print(SB3_MISSING, file=sys.stderr)
    timing_path = out / "timing.json"
    history = _past_invocations(timing_path)
    if interim:
        return _interim_report(profile, tuple(with_algos), trials, out, history)
    order = [name for name in SECTIONS if any(section_of(t) == name for t in trials)]
    phase = {"key": SECTION_WALL[order[0] if order else "paper"], "t0": time.perf_counter()}
    this: dict[str, Any] = {key: 0.0 for key in SECTION_WALL.values()}
    this.update(workers=workers, backend=backend, group_size=group_size, trials_run=0)
    lock, stop = threading.Lock(), threading.Event()

    def save_timing(finished: int = 0) -> None:
        # kept current while trials run, so a killed invocation still counts
        with lock:
            this[phase["key"]] += time.perf_counter() - phase["t0"]
            phase["t0"] = time.perf_counter()
            this["trials_run"] += finished
            if out.is_dir():
                write_json(timing_path, {"complete": False, **_timing_totals(history + [this])})

    def heartbeat() -> None:
        while not stop.wait(TIMING_HEARTBEAT_S):
            save_timing()

    beat = threading.Thread(target=heartbeat, name="timing", daemon=True)
    beat.start()
    by_name: dict[str, dict[str, Any]] = {}
    try:
        for section in order:  # each section is timed on its own
            chunk = [t for t in trials if section_of(t) == section]
            save_timing()
            with lock:
                phase.update(key=SECTION_WALL[section], t0=time.perf_counter())
            for r in run_trials(
                chunk,
                out / "runs",
                backend,
                workers,
                address,
                progress,
                lambda r: save_timing(1),
                group_size,
            ):
                by_name[r["name"]] = r
        results = [by_name[t.name] for t in trials]
    finally:  # an interrupted invocation (Ctrl-C, a failed trial) still records its wall time
        stop.set()
        beat.join()
        save_timing()
    payload = _payload(profile, with_algos, results)
    write_json(out / "results.json", payload)
    timing = {
        "complete": True,
        **_timing_totals(history + [this]),
        "trials": {r["name"]: _timing(r) for r in results},
    }
    write_json(timing_path, timing)
    write_report(out, payload, timing, video=video)
    return payload


def _is_sb3(trial: Trial) -> bool:
    return trial.run.get("algo") == "sb3-dqn"


SECTIONS = ("paper", "stochastic", "3d", "multi", "scaling", "sb3")
"""The parts of a reproduction (`--sections`), in the order an invocation runs them."""
SECTION_WALL = {
    "paper": "wall_s",
    "stochastic": "stochastic_wall_s",
    "3d": "three_d_wall_s",
    "multi": "multi_wall_s",
    "scaling": "scaling_wall_s",
    "sb3": "sb3_wall_s",
}
"""timing.json's key for each section's wall time (`wall_s`: the paper's protocol, no SB3)."""
_GROUP_SECTION = {
    "stochastic": "stochastic",
    "three_d": "3d",
    "multi": "multi",
    "scaling": "scaling",
}


def section_of(trial: Trial) -> str:
    """The section a trial belongs to (SECTIONS)."""
    if _is_sb3(trial):
        return "sb3"
    return _GROUP_SECTION.get(trial.tags.get("group", ""), "paper")


def profile_sections(profile: Profile) -> tuple[str, ...]:
    """The sections a profile runs, in SECTIONS order."""
    present = {
        "paper": profile.paper,
        "stochastic": profile.stochastic is not None,
        "3d": profile.three_d is not None,
        "multi": profile.multi is not None,
        "scaling": profile.scaling is not None,
        "sb3": profile.sb3,
    }
    return tuple(s for s in SECTIONS if present[s])


def with_sections(profile: Profile, sections: Sequence[str]) -> Profile:
    """The profile reduced to `sections` (each one the profile runs)."""
    have = profile_sections(profile)
    if len(set(sections)) != len(sections):
        raise ValueError(f"--sections: a section is named twice in {','.join(sections)}")
    for name in sections:
        if name not in SECTIONS:
            raise ValueError(
                f"--sections: unknown section {name!r} (choose from {', '.join(SECTIONS)})"
            )
        if name not in have:
            raise ValueError(
                f"--sections: the {profile.name} profile has no {name} section "
                f"(it has {', '.join(have)})"
            )
    chosen = set(sections)
    return replace(
        profile,
        paper="paper" in chosen,
        sb3="sb3" in chosen,
        stochastic=profile.stochastic if "stochastic" in chosen else None,
        three_d=profile.three_d if "3d" in chosen else None,
        multi=profile.multi if "multi" in chosen else None,
        scaling=profile.scaling if "scaling" in chosen else None,
    )


def _payload(
    profile: Profile, with_algos: tuple[str, ...], results: list[dict[str, Any]]
) -> dict[str, Any]:
    """results.json: the profile, versions, every trial without wall-clock figures, the tables."""
    from dronenav_mj.experiments.report import aggregate

    return {
        "profile": asdict(profile),
        "with_algos": list(with_algos),
        "versions": versions(),
        "cpu": machines(results),
        "trials": [_without_timing(r) for r in results],
        **aggregate(results, profile),
    }


def machines(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The distinct `cpu` records of the trials' runs (each trial's lives in its summary.json)."""
    from dronenav_mj.numerics import environment

    found: list[dict[str, Any]] = []
    for r in results:
        record = (r.get("summary") or {}).get("cpu")
        if record is not None and record not in found:
            found.append(record)
    return found or [environment()]


def _interim_report(
    profile: Profile,
    with_algos: tuple[str, ...],
    trials: list[Trial],
    out: Path,
    history: list[dict[str, Any]],
) -> dict[str, Any]:
    """report-interim.md and results-interim.json over the trials that have finished."""
    from dronenav_mj.experiments.report import write_report
    from dronenav_mj.train import write_json

    done = []
    for trial in trials:
        path = out / "runs" / trial.name / "result.json"
        if path.is_file():
            done.append(json.loads(path.read_text()))
    if not done:
        raise ValueError(f"{out}: no finished trials of the {profile.name} profile to report yet")
    payload = {
        "complete": False,
        "trials_finished": len(done),
        "trials_total": len(trials),
        **_payload(profile, with_algos, done),
    }
    write_json(out / "results-interim.json", payload)
    timing = _timing_totals(history)
    finished = {r["name"] for r in done}
    groups: dict[str, list[int]] = {}
    for trial in trials:
        counts = groups.setdefault(trial.tags["group"], [0, 0])
        counts[0] += trial.name in finished
        counts[1] += 1
    progress = ", ".join(f"{g} {a}/{b}" for g, (a, b) in groups.items())
    note = (
        f"**Interim report: {len(done)} of {len(trials)} trials have finished** ({progress}). "
        "Every table covers the finished runs only; rows and claims change as the rest complete."
    )
    write_report(out, payload, timing, video=False, name="report-interim.md", note=note)
    return payload


def _past_invocations(path: Path) -> list[dict[str, Any]]:
    """Earlier invocations recorded in timing.json (none when it is missing or unreadable)."""
    try:
        history = json.loads(path.read_text()).get("invocations", [])
    except (OSError, ValueError, AttributeError):
        return []
    return [h for h in history if isinstance(h, dict) and isinstance(h.get("wall_s"), (int, float))]


def _timing_totals(invocations: list[dict[str, Any]]) -> dict[str, Any]:
    last = invocations[-1] if invocations else {}
    return {
        **{key: sum(h.get(key, 0.0) for h in invocations) for key in SECTION_WALL.values()},
        "workers": last.get("workers"),
        "backend": last.get("backend"),
        "invocations": invocations,
    }


TIMING_KEYS = ("wall_s", "steps_per_s", "trial_wall_s", "wall_to_solve", "evaluations", "traceback")
MACHINE_KEYS = ("cpu",)
"""Kept once at the top of results.json, so trials compare across machines."""


def _without_timing(obj: Any) -> Any:
    """A copy of a result without wall-clock figures (so results do not depend on the machine load)."""
    if isinstance(obj, dict):
        skip = TIMING_KEYS + MACHINE_KEYS
        return {k: _without_timing(v) for k, v in obj.items() if k not in skip}
    if isinstance(obj, list):
        return [_without_timing(v) for v in obj]
    return obj


def _timing(result: dict[str, Any]) -> dict[str, Any]:
    summary = result.get("summary") or {}
    curve = result.get("curve") or {}
    return {
        "trial_wall_s": result.get("trial_wall_s"),
        "train_wall_s": summary.get("wall_s"),
        "steps_per_s": summary.get("steps_per_s"),
        "wall_to_solve": curve.get("wall_to_solve"),
        "evaluations": curve.get("evaluations"),
    }


def versions() -> dict[str, str]:
    """Versions of Python and the packages that produce the numbers."""
    import gymnasium
    import mujoco
    import numpy
    import torch

    from dronenav_mj import __version__

    out = {
        "dronenav_mj": __version__,
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "mujoco": mujoco.__version__,
        "platform": platform.platform(),
    }
    try:
        import stable_baselines3

        out["stable_baselines3"] = stable_baselines3.__version__
    except ImportError:
        pass
    return out


def load_results(out: str | Path) -> dict[str, Any]:
    """results.json of a finished reproduction."""
    return json.loads((Path(out) / "results.json").read_text())
