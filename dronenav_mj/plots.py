"""The paper's figures from run directories, as PNGs (matplotlib's Agg canvas, no pyplot state).

Figures: return per episode (Fig. 1), the greedy path on the map (Fig. 2), DQN training loss
(Fig. 3), two agents' paths side by side (Fig. 4), the collision rate over training (Fig. 5) and
the greedy policy flown in the physics world with its clearance to the pillars. Runs that differ
only in their seed (same algo, world, map and observation) are drawn as one mean with a band.
"""

from __future__ import annotations

import csv
import json
import math
import os
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dronenav_mj.maps import Cell, GridMap, astar_path

FIGURES = (
    "fig1_return.png",
    "fig2_path.png",
    "fig3_loss.png",
    "fig4_paths.png",
    "fig5_collisions.png",
    "physics_flight.png",
)
COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22")
HIT_COLOR = "#d62728"
PILLAR_COLOR = "#4a4a55"
MOVER_COLOR = "#e68c1e"
MAX_STEP_LABELS = 40
DPI = 110


@dataclass
class Run:
    """One run directory: its config, metrics columns and (optional) eval.json."""

    path: Path
    cfg: Any
    config: dict[str, Any]
    metrics: dict[str, np.ndarray]
    evaluation: dict[str, Any] | None = None

    @property
    def key(self) -> tuple[str, str, str, str]:
        """What makes runs the same experiment: algo, world, map and observation mode."""
        c = self.config
        return (str(c["algo"]), str(c["world"]), str(c["map"]), str(c["obs_mode"]))

    @property
    def grid(self) -> GridMap:
        """The run's map (with its start and goal)."""
        from dronenav_mj.maps import load_map

        return load_map(self.cfg.map, self.cfg.start, self.cfg.goal)


@dataclass
class Group:
    """Runs of one experiment over several seeds."""

    key: tuple[str, str, str, str]
    runs: list[Run] = field(default_factory=list)
    label: str = ""
    color: str = COLORS[0]


# ---------------------------------------------------------------- loading


def read_metrics(path: Path) -> dict[str, np.ndarray]:
    """metrics.csv as float columns (empty and 'nan' cells are NaN)."""
    if not path.is_file():
        raise ValueError(f"{path}: missing (not a training run directory)")
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ValueError(f"{path}: no episodes logged")
    columns: dict[str, np.ndarray] = {}
    for name in rows[0]:
        values = []
        for row in rows:
            cell = (row.get(name) or "").strip()
            try:
                values.append(float(cell) if cell else math.nan)
            except ValueError:
                values.append(math.nan)
        columns[name] = np.asarray(values, dtype=np.float64)
    for name in ("episode", "return", "success", "collision"):
        if name not in columns:
            raise ValueError(f"{path}: no {name!r} column")
    return columns


def load_run(path: str | Path) -> Run:
    """A run directory's config, metrics and eval.json; ValueError when it is not a run."""
    from dronenav_mj.train import load_run_config

    path = Path(path)
    if not path.exists():
        raise ValueError(f"{path}: run directory not found")
    if not path.is_dir():
        raise ValueError(f"{path}: not a directory")
    if not any(path.iterdir()):
        raise ValueError(f"{path}: run directory is empty")
    cfg = load_run_config(path)
    config = json.loads((path / "config.json").read_text(encoding="utf-8"))
    metrics = read_metrics(path / "metrics.csv")
    evaluation = None
    eval_path = path / "eval.json"
    if eval_path.is_file():
        try:
            evaluation = json.loads(eval_path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(f"{eval_path}: not valid JSON ({exc})") from None
    return Run(path, cfg, config, metrics, evaluation)


def group_runs(runs: list[Run]) -> list[Group]:
    """Runs grouped by experiment (in first-seen order), each with a label and a colour."""
    groups: dict[tuple[str, str, str, str], Group] = {}
    for run in runs:
        groups.setdefault(run.key, Group(run.key)).runs.append(run)
    out = list(groups.values())
    varying = [i for i in range(1, 4) if len({g.key[i] for g in out}) > 1]
    for i, g in enumerate(out):
        extra = [g.key[j] for j in varying]
        g.label = g.key[0] + (f" ({', '.join(extra)})" if extra else "")
        if len(g.runs) > 1:
            g.label += f", {len(g.runs)} seeds"
        g.color = COLORS[i % len(COLORS)]
    return out


# ---------------------------------------------------------------- series


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over `window` values (fewer at the start), NaNs ignored."""
    v = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(v)
    s = np.concatenate([[0.0], np.cumsum(np.where(ok, v, 0.0))])
    c = np.concatenate([[0], np.cumsum(ok)])
    idx = np.arange(1, len(v) + 1)
    lo = np.maximum(0, idx - window)
    n = c[idx] - c[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (s[idx] - s[lo]) / np.maximum(n, 1), np.nan)


def figure_window(groups: list[Group]) -> int:
    """One moving-average window for a figure, from its longest run."""
    return default_window(max(len(r.metrics["episode"]) for g in groups for r in g.runs))


def default_window(episodes: int) -> int:
    """Moving-average window: a tenth of the run, between 1 and 100 episodes."""
    return int(min(100, max(1, episodes // 10)))


def _stack(group: Group, column: str) -> np.ndarray:
    """(seeds, episodes) array of a column, cut to the shortest run."""
    n = min(len(r.metrics["episode"]) for r in group.runs)
    rows = [r.metrics.get(column, np.full(n, np.nan))[:n] for r in group.runs]
    return np.vstack(rows)


def _draw_series(
    ax: Any, group: Group, column: str, window: int, raw: bool, ylog: bool = False
) -> bool:
    """Raw and moving average of a column; several seeds as mean ± std band. False if no data."""
    data = _stack(group, column)
    if not np.isfinite(data).any():
        return False
    x = np.arange(1, data.shape[1] + 1)
    smooth = np.vstack([moving_average(row, window) for row in data])
    with np.errstate(invalid="ignore"), _quiet_nan_warnings():
        mean_raw = np.nanmean(data, axis=0)
        mean = np.nanmean(smooth, axis=0)
        std = np.nanstd(smooth, axis=0)
    if raw:
        ax.plot(x, mean_raw, color=group.color, alpha=0.25, linewidth=0.8)
    ax.plot(x, mean, color=group.color, linewidth=1.8, label=group.label)
    if data.shape[0] > 1:
        lo, hi = mean - std, mean + std
        if ylog:
            lo = np.where(lo > 0, lo, np.nan)
        ax.fill_between(x, lo, hi, color=group.color, alpha=0.2, linewidth=0)
    return True


class _quiet_nan_warnings:
    """Silence numpy's all-NaN slice warnings inside a block."""

    def __enter__(self) -> None:
        import warnings

        self._ctx = warnings.catch_warnings()
        self._ctx.__enter__()
        warnings.simplefilter("ignore", category=RuntimeWarning)

    def __exit__(self, *exc: Any) -> None:
        self._ctx.__exit__(*exc)


# ---------------------------------------------------------------- figure helpers


def _figure(width: float, height: float, ncols: int = 1) -> tuple[Any, Any]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    axes = fig.subplots(1, ncols)
    return fig, axes


def save_png(fig: Any, path: Path) -> Path:
    """Render a figure to PNG through a temp file in the same folder and a rename."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    tmp = path.parent / f".{path.stem}.{os.getpid()}-{uuid.uuid4().hex[:8]}.png"
    try:
        fig.savefig(tmp, format="png", dpi=DPI)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _note(ax: Any, text: str) -> None:
    ax.text(
        0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", fontsize=10, color="0.4"
    )


def _caption(window: int, groups: list[Group]) -> str:
    text = f"episode (line: {window}-episode moving average"
    if any(len(g.runs) > 1 for g in groups):
        text += "; band: ±1 std over seeds"
    return text + ")"


# ---------------------------------------------------------------- training curves


def plot_returns(groups: list[Group], path: Path) -> Path:
    """Fig. 1: return per episode, raw (faint) and moving average, one line per experiment."""
    fig, ax = _figure(7.0, 4.2)
    window = figure_window(groups)
    for g in groups:
        _draw_series(ax, g, "return", window, raw=True)
    ax.set_xlabel(_caption(window, groups))
    ax.set_ylabel("return")
    ax.set_title("Return per episode")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return save_png(fig, path)


def plot_loss(groups: list[Group], path: Path) -> Path:
    """Fig. 3: training loss per episode of the agents that log one (DQN family)."""
    fig, ax = _figure(7.0, 4.2)
    window = figure_window(groups)
    drawn, missing = [], []
    for g in groups:
        data = _stack(g, "loss")
        positive = np.isfinite(data) & (data > 0)
        if _draw_series(ax, g, "loss", window, raw=True, ylog=bool(positive.any())):
            drawn.append(g)
        else:
            missing.append(g.label)
    if drawn:
        if all((_stack(g, "loss")[np.isfinite(_stack(g, "loss"))] > 0).all() for g in drawn):
            ax.set_yscale("log")
        ax.legend(loc="best", fontsize=8)
    else:
        _note(ax, "no training loss logged by these runs")
    ax.set_title("Training loss per episode")
    if missing and drawn:
        ax.text(
            0.01,
            0.01,
            "no loss logged: " + ", ".join(missing),
            transform=ax.transAxes,
            fontsize=8,
            color="0.4",
        )
    ax.set_xlabel(_caption(window, groups))
    ax.set_ylabel("mean loss")
    ax.grid(alpha=0.3)
    return save_png(fig, path)


def plot_collisions(groups: list[Group], path: Path) -> Path:
    """Fig. 5: fraction of episodes ending in a collision, over a moving window."""
    fig, ax = _figure(7.0, 4.2)
    window = figure_window(groups)
    for g in groups:
        _draw_series(ax, g, "collision", window, raw=False)
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel(_caption(window, groups))
    ax.set_ylabel("collision rate")
    ax.set_title("Episodes ending in a collision")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return save_png(fig, path)


# ---------------------------------------------------------------- greedy paths


def greedy_path(run: Run) -> dict[str, Any]:
    """The run's greedy path on its map: eval.json's first rollout, else a grid-world rollout."""
    grid = run.grid
    ev = run.evaluation
    rollouts = (ev or {}).get("rollouts") or []
    if rollouts and rollouts[0].get("cells"):
        r = rollouts[0]
        return {
            "cells": [tuple(c) for c in r["cells"]],
            "start": tuple(r.get("start") or r["cells"][0]),
            "goal": tuple(r.get("goal") or grid.goal),
            "outcome": _outcome(r),
            "source": f"eval.json, {(ev or {}).get('world', run.config['world'])} world",
        }
    agent_file = run.path / "agent.pt"
    if not agent_file.is_file():
        raise ValueError(f"{agent_file}: missing, and no eval.json with a rollout")
    from dronenav_mj.agents.registry import load_agent
    from dronenav_mj.evaluate import agent_policy, rollout
    from dronenav_mj.train import env_from_config

    agent = load_agent(agent_file)
    env = env_from_config(run.cfg, world="grid")
    try:
        r = rollout(
            env,
            agent_policy(agent),
            seed=run.cfg.seed,
            options={"start": grid.start, "goal": grid.goal},
        )
    finally:
        env.close()
    return {
        "cells": [tuple(c) for c in r["cells"]],
        "start": tuple(r["start"]),
        "goal": tuple(r["goal"]),
        "outcome": _outcome(r),
        "source": "greedy rollout, grid world",
    }


def _outcome(r: dict[str, Any]) -> str:
    """A rollout's outcome (eval.json files written before rollouts named it: from its flags)."""
    if "outcome" in r:
        return r["outcome"]
    from dronenav_mj.evaluate import episode_outcome

    flags = {"is_success": r.get("success"), "collision": r.get("collision")}
    flags["unstable"] = r.get("unstable")
    return episode_outcome(flags, bool(r.get("timeout")))


def _draw_map(ax: Any, grid: GridMap, start: Cell, goal: Cell, radius: float = 0.3) -> None:
    """Cells, pillars, start and goal in cell units, north up.

    A 3D map is drawn from above: each column of cells as a square shaded by how many of its
    layers are blocked (the count written in it), start and goal with their layer.
    """
    from matplotlib.patches import Circle, Rectangle

    n = grid.size
    ax.set_xlim(-0.5, n - 0.5)
    ax.set_ylim(-0.5, n - 0.5)
    ax.set_aspect("equal")
    ax.set_xticks(range(n))
    ax.set_yticks(range(n))
    ax.set_xticks(np.arange(-0.5, n, 1.0), minor=True)
    ax.set_yticks(np.arange(-0.5, n, 1.0), minor=True)
    ax.grid(which="minor", color="0.85", linewidth=0.6)
    ax.tick_params(which="both", length=0, labelsize=7)
    ax.set_facecolor("#f4f4f0")
    if grid.height:
        _draw_columns(ax, grid)
    for x, y in (c for c in grid.obstacles if not grid.height):
        ax.add_patch(Circle((x, y), radius, color=PILLAR_COLOR, zorder=2))
    for route in grid.movers:  # the route as a dashed loop, the step-0 cell as a pillar
        loop = np.array([*route, route[0]], dtype=float)
        ax.plot(loop[:, 0], loop[:, 1], "--", color=MOVER_COLOR, linewidth=1.0, zorder=2)
        ax.add_patch(Circle(route[0], radius, color=MOVER_COLOR, alpha=0.8, zorder=2))
    ax.add_patch(
        Rectangle((start[0] - 0.4, start[1] - 0.4), 0.8, 0.8, color="#f2c46d", alpha=0.8, zorder=1)
    )
    ax.add_patch(
        Rectangle((goal[0] - 0.45, goal[1] - 0.45), 0.9, 0.9, color="#3cb44b", alpha=0.6, zorder=1)
    )
    s_label, g_label = ("S", "G") if not grid.height else (f"S z{start[2]}", f"G z{goal[2]}")
    ax.text(start[0], start[1] - 0.32, s_label, ha="center", va="bottom", fontsize=7, zorder=3)
    ax.text(goal[0], goal[1] - 0.32, g_label, ha="center", va="bottom", fontsize=7, zorder=3)


def _draw_columns(ax: Any, grid: GridMap) -> None:
    """A 3D map's obstacle voxels from above: per (x, y), a square as dark as its blocked share."""
    from matplotlib.patches import Rectangle

    counts: dict[tuple[int, int], int] = {}
    for x, y, _ in grid.obstacles:
        counts[(x, y)] = counts.get((x, y), 0) + 1
    for (x, y), k in counts.items():
        share = k / grid.height
        ax.add_patch(
            Rectangle((x - 0.45, y - 0.45), 0.9, 0.9, color=PILLAR_COLOR, alpha=share, zorder=2)
        )
        ink = "white" if share > 0.5 else "0.2"
        ax.text(x, y, str(k), ha="center", va="center", fontsize=6, color=ink, zorder=3)


def _draw_path(ax: Any, grid: GridMap, path: dict[str, Any], color: str) -> None:
    """Arrows from cell to cell with step indices; a collision ends in a red cross.

    Each direction of a cell edge has its own lane (arrows are shifted to their right), and an
    edge flown several times carries one label listing its first steps.
    """
    cells = [tuple(c) for c in path["cells"]]
    if grid.height:  # seen from above: a climb or descent is a triangle at its cell
        for a, b in zip(cells, cells[1:]):
            if a[:2] == b[:2] and a != b:
                up = b[2] > a[2]
                mark = "^" if up else "v"
                ax.plot(a[0] + 0.22, a[1] + (0.1 if up else -0.1), marker=mark, color=color)
    edges: dict[tuple[Cell, Cell], list[int]] = {}
    for i in range(len(cells) - 1):
        if cells[i][:2] != cells[i + 1][:2]:  # equal (x, y): off-grid (stayed put) or vertical
            edges.setdefault((cells[i], cells[i + 1]), []).append(i + 1)
    every = max(1, math.ceil(len(edges) / MAX_STEP_LABELS))
    last_step = len(cells) - 1
    for k, ((a, b), steps) in enumerate(edges.items()):
        (x0, y0), (x1, y1) = a[:2], b[:2]
        hit = b in grid.obstacles
        ox, oy = 0.07 * (y1 - y0), -0.07 * (x1 - x0)
        tip = (x0 + 0.55 * (x1 - x0), y0 + 0.55 * (y1 - y0)) if hit else (x1, y1)
        ax.annotate(
            "",
            xy=(tip[0] + ox, tip[1] + oy),
            xytext=(x0 + ox, y0 + oy),
            arrowprops={
                "arrowstyle": "-|>",
                "color": HIT_COLOR if hit else color,
                "lw": 1.6,
                "shrinkA": 4,
                "shrinkB": 0 if hit else 4,
            },
            zorder=4,
        )
        if hit:
            ax.plot(*tip, marker="x", color=HIT_COLOR, markersize=10, mew=2.5, zorder=5)
        if k % every == 0 or last_step in steps:
            text = ",".join(str(v) for v in steps[:3]) + (
                f"… ×{len(steps)}" if len(steps) > 3 else ""
            )
            mx, my = (x0 + tip[0]) / 2 + 1.5 * ox, (y0 + tip[1]) / 2 + 1.5 * oy
            ha = "left" if ox > 0 else "right" if ox < 0 else "center"
            va = "bottom" if oy > 0 else "top" if oy < 0 else "center"
            ax.text(mx, my, text, fontsize=6.5, ha=ha, va=va, color="0.15", zorder=6)
    bumps = sum(1 for i in range(len(cells) - 1) if cells[i] == cells[i + 1])
    if bumps:
        ax.text(
            0.01,
            0.01,
            f"{bumps} off-grid move{'s' if bumps != 1 else ''} (drone stayed put)",
            transform=ax.transAxes,
            fontsize=7,
            color="0.35",
        )


def _path_title(label: str, grid: GridMap, path: dict[str, Any]) -> str:
    steps = len(path["cells"]) - 1
    best = astar_path(grid, path["start"], path["goal"])
    optimum = len(best) - 1 if best else "?"
    return f"{label}: {path['outcome']} in {steps} steps (A* {optimum})"


def plot_path(group: Group, path: Path) -> Path:
    """Fig. 2: the greedy path of an experiment's first run on its map."""
    run = group.runs[0]
    grid = run.grid
    p = greedy_path(run)
    fig, ax = _figure(5.6, 5.9)
    _draw_map(ax, grid, p["start"], p["goal"])
    _draw_path(ax, grid, p, group.color)
    ax.set_title(_path_title(f"{group.key[0]} (seed {run.cfg.seed})", grid, p), fontsize=10)
    ax.set_xlabel(f"x (cell) — {p['source']}", fontsize=8)
    ax.set_ylabel("y (cell)", fontsize=8)
    return save_png(fig, path)


def plot_paths_compare(groups: list[Group], path: Path) -> Path:
    """Fig. 4: two agents' greedy paths side by side on the first one's map (A* if only one)."""
    first = groups[0].runs[0]
    grid = first.grid
    panels: list[tuple[str, dict[str, Any], str]] = []
    for g in groups[:2]:
        p = greedy_path(g.runs[0])
        panels.append((g.label, p, g.color))
    same_map = len(groups) > 1 and groups[1].runs[0].grid == grid
    if len(panels) == 1 or not same_map:
        best = astar_path(grid, grid.start, grid.goal) or [grid.start]
        astar = {
            "cells": best,
            "start": grid.start,
            "goal": grid.goal,
            "outcome": "success",
            "source": "A* oracle",
        }
        panels = [panels[0], ("A* oracle", astar, "0.3")]
    fig, axes = _figure(10.5, 5.6, ncols=2)
    for ax, (label, p, color) in zip(axes, panels):
        _draw_map(ax, grid, p["start"], p["goal"])
        _draw_path(ax, grid, p, color)
        ax.set_title(_path_title(label, grid, p), fontsize=10)
    return save_png(fig, path)


# ---------------------------------------------------------------- physics flight


def physics_available() -> bool:
    """Whether the physics world can be built here (mujoco and QuadNavEnv import)."""
    try:
        import dronenav_mj.envs.physics  # noqa: F401
    except Exception:
        return False
    return True


def fly_greedy(run: Run, max_steps: int | None = None) -> dict[str, Any]:
    """Fly the run's greedy agent in the physics world; per-tick positions and pillar clearance."""
    from dronenav_mj.agents.registry import load_agent
    from dronenav_mj.evaluate import agent_policy, rollout
    from dronenav_mj.sim.rules import box_distance
    from dronenav_mj.sim.scene import cell_centre, voxel_boxes
    from dronenav_mj.train import env_from_config

    agent_file = run.path / "agent.pt"
    if not agent_file.is_file():
        raise ValueError(f"{agent_file}: missing (needed to fly the physics world)")
    agent = load_agent(agent_file)
    policy = agent_policy(agent)
    grid = run.grid
    env = env_from_config(run.cfg, world="physics")
    base = env.unwrapped
    size = float(base.cell_size)
    radius = float(base.scene.config.pillar_radius)
    pillars = np.array(
        [cell_centre(c, size) for c in sorted(grid.obstacles) if not grid.height], dtype=np.float64
    ).reshape(-1, 2)
    body = int(base.scene.drone_body)
    drone_radius = _drone_radius(base)
    best = astar_path(grid, grid.start, grid.goal)
    cap = max_steps or max(20, 4 * (len(best) - 1 if best else grid.size))
    times: list[float] = []
    xy: list[tuple[float, float]] = []
    heights: list[float] = []
    action_ends: list[float] = []

    def sample(_env: Any = None) -> None:
        p = base.data.xpos[body]
        times.append(float(base.data.time))
        xy.append((float(p[0]), float(p[1])))
        heights.append(float(p[2]))

    last: dict[str, Any] = {}

    def stepped(before: Any, action: int, reward: float, info: dict[str, Any]) -> None:
        action_ends.append(float(base.data.time))
        last.clear()
        last.update(info)

    def started(obs: Any, info: dict[str, Any]) -> None:
        sample()
        base.on_tick = sample

    previous = base.on_tick
    try:
        r = rollout(
            env,
            policy,
            seed=run.cfg.seed,
            options={"start": grid.start, "goal": grid.goal},
            max_steps=cap,
            on_reset=started,
            on_step=stepped,
        )
    finally:
        base.on_tick = previous
        env.close()
    cells = [tuple(c) for c in r["cells"]]
    outcome = r["outcome"]
    if outcome == "cut":
        outcome = f"stopped after {r['length']} steps"
    info = last
    pts = np.asarray(xy, dtype=np.float64)
    if grid.height:  # a stack's boxes: the 3D distance to the nearest box surface
        boxes = voxel_boxes(grid, base.scene.config)
        lo = np.array([np.subtract(c, h) for _, c, h, _ in boxes]).reshape(-1, 3)
        hi = np.array([np.add(c, h) for _, c, h, _ in boxes]).reshape(-1, 3)
        clearance = box_distance(lo, hi, np.column_stack([pts.reshape(-1, 2), heights]))
    elif len(pillars):
        d = np.sqrt(((pts[:, None, :] - pillars[None, :, :]) ** 2).sum(axis=2)).min(axis=1)
        clearance = d - radius
    else:
        clearance = np.full(len(pts), np.inf)
    return {
        "t": np.asarray(times),
        "xy": pts,
        "clearance": clearance,
        "cells": cells,
        "action_ends": action_ends,
        "outcome": outcome,
        "cell_size": size,
        "pillar_radius": radius,
        "drone_radius": drone_radius,
        "collision_with": info.get("collision_with"),
    }


def _drone_radius(base: Any) -> float:
    """Horizontal reach of the drone's collision geoms from its centre (bounding spheres)."""
    m = base.model
    reach = [float(np.hypot(*m.geom_pos[g][:2]) + m.geom_rbound[g]) for g in base.scene.drone_geoms]
    return max(reach) if reach else 0.0


def plot_flight(group: Group, path: Path) -> Path:
    """The greedy agent flown in MuJoCo: x–y trajectory over its grid path, and pillar clearance."""
    from matplotlib.collections import LineCollection

    run = group.runs[0]
    grid = run.grid
    f = fly_greedy(run)
    c = f["cell_size"]
    obstacle = "box (3D)" if grid.height else "pillar"
    fig, (ax, ax2) = _figure(11.0, 5.2, ncols=2)
    # the map in cell units; world metres are (cell + 0.5)·c
    _draw_map(ax, grid, grid.start, grid.goal, radius=f["pillar_radius"] / c)
    cells = np.asarray(f["cells"], dtype=np.float64)
    ax.plot(
        cells[:, 0], cells[:, 1], "o--", color="0.55", lw=1.0, ms=3, label="grid path", zorder=3
    )
    u = f["xy"] / c - 0.5
    clear = np.clip(f["clearance"], 0.0, None)
    finite = np.isfinite(clear)
    top = float(np.percentile(clear[finite], 95)) if finite.any() else 1.0
    if len(u) > 1:
        segs = np.stack([u[:-1], u[1:]], axis=1)
        lc = LineCollection(segs, cmap="viridis_r", linewidths=2.2, zorder=4)
        lc.set_array(np.where(np.isfinite(clear[:-1]), clear[:-1], top))
        lc.set_clim(0.0, max(top, 1e-3))
        ax.add_collection(lc)
        fig.colorbar(lc, ax=ax, shrink=0.8, label=f"clearance to nearest {obstacle} (m)")
    ax.plot([], [], color="#3b528b", lw=2.2, label="flown x–y")
    ax.legend(loc="lower right", fontsize=7)
    ax.set_title(f"{group.key[0]} flown in MuJoCo: {f['outcome']}", fontsize=10)
    ax.set_xlabel(f"x (cell; 1 cell = {c:g} m)", fontsize=8)
    t = f["t"] - (f["t"][0] if len(f["t"]) else 0.0)
    ax2.plot(
        t, f["clearance"], color=group.color, lw=1.4, label=f"drone centre to {obstacle} surface"
    )
    ax2.axhline(f["drone_radius"], color="#d62728", ls="--", lw=1.0, label="drone radius (contact)")
    t0 = f["t"][0] if len(f["t"]) else 0.0
    for end in f["action_ends"]:
        ax2.axvline(end - t0, color="0.85", lw=0.6, zorder=0)
    ax2.set_xlabel("sim time (s); grey lines end grid actions")
    ax2.set_ylabel("clearance (m)")
    if finite.any():
        ax2.set_ylim(bottom=min(0.0, float(np.nanmin(f["clearance"]))) - 0.02)
    else:
        _note(ax2, "no pillars on this map")
    ax2.set_title("Clearance along the flight", fontsize=10)
    ax2.grid(alpha=0.3)
    ax2.legend(loc="upper right", fontsize=7)
    return save_png(fig, path)


# ---------------------------------------------------------------- all figures


def make_plots(run_dirs: list[Path], out: Path) -> list[Path]:
    """Write every figure the runs support into `out`; returns the PNG paths."""
    if not run_dirs:
        raise ValueError("no run directories given")
    runs = [load_run(Path(d)) for d in run_dirs]
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    groups = group_runs(runs)
    written = [
        plot_returns(groups, out / FIGURES[0]),
        plot_path(groups[0], out / FIGURES[1]),
        plot_loss(groups, out / FIGURES[2]),
        plot_paths_compare(groups, out / FIGURES[3]),
        plot_collisions(groups, out / FIGURES[4]),
    ]
    if physics_available():
        physics = [g for g in groups if g.key[1] == "physics"] or groups
        written.append(plot_flight(physics[0], out / FIGURES[5]))
    return written
