"""Multi-drone scenarios: K (start, goal) pairs on one map, from `.scen` files, `agent:` lines or at random."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dronenav_mj.mapf import prioritized
from dronenav_mj.maps import Cell, GridMap, load_map

SCEN_VERSION = "version 1"
SCEN_FIELDS = 9
RANDOM = "random"


@dataclass(frozen=True)
class ScenEntry:
    """One line of a Moving AI `.scen` file, its cells in this project's coordinates."""

    bucket: int
    map_name: str
    width: int
    height: int
    start: Cell
    goal: Cell
    optimal_length: float
    line: int


@dataclass(frozen=True)
class Scenario:
    """K drones on one map: drone i starts in starts[i] and leaves the map at goals[i]."""

    grid: GridMap
    starts: tuple[Cell, ...]
    goals: tuple[Cell, ...]

    def __post_init__(self) -> None:
        _check_flat(self.grid)
        if len(self.starts) != len(self.goals) or not self.starts:
            raise ValueError("a scenario needs as many goals as starts, at least one")
        pairs = list(zip(self.starts, self.goals))
        for i, (s, g) in enumerate(pairs):
            try:
                self.grid.check_agent(s, g, pairs[:i])
            except ValueError as exc:
                raise ValueError(f"drone {i}: {exc}") from None

    @property
    def agents(self) -> int:
        """Number of drones."""
        return len(self.starts)


def _check_flat(grid: GridMap) -> None:
    if grid.height:
        raise ValueError(f"{grid.name or 'map'}: 3D maps are not supported with several drones")


def parse_scen(text: str, source: str = "<scen>") -> list[ScenEntry]:
    """Parse a Moving AI `.scen` file (`version 1`); y is flipped to this project's south origin."""
    lines = text.split("\n")
    if not lines or lines[0].strip().lower() != SCEN_VERSION:
        raise ValueError(f"{source}:1: expected the header {SCEN_VERSION!r}")
    entries = []
    for i, raw in enumerate(lines[1:], 2):
        line = raw.rstrip("\r")
        if not line.strip():
            continue
        parts = line.split("\t") if "\t" in line else line.split()
        if len(parts) != SCEN_FIELDS:
            raise ValueError(
                f"{source}:{i}: expected {SCEN_FIELDS} fields (bucket, map, width, height, "
                f"start x, start y, goal x, goal y, optimal length), got {len(parts)}"
            )
        try:
            bucket, w, h, sx, sy, gx, gy = (int(parts[k]) for k in (0, 2, 3, 4, 5, 6, 7))
            opt = float(parts[8])
        except ValueError:
            raise ValueError(f"{source}:{i}: a number field is not a number: {line!r}") from None
        for label, x, y in (("start", sx, sy), ("goal", gx, gy)):
            if not (0 <= x < w and 0 <= y < h):
                raise ValueError(f"{source}:{i}: {label} ({x}, {y}) lies outside {w}x{h}")
        entries.append(
            ScenEntry(bucket, parts[1], w, h, (sx, h - 1 - sy), (gx, h - 1 - gy), opt, i)
        )
    if not entries:
        raise ValueError(f"{source}: no agents")
    return entries


def read_text(path: Path, what: str) -> str:
    """A text file's contents, or a one-line ValueError saying why not."""
    if not path.is_file():
        raise ValueError(f"{what} {str(path)!r} is not a file")
    try:
        return path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not UTF-8 text") from None


def random_scenario(
    grid: GridMap, agents: int, seed: int = 0, allow_wait: bool = False, tries: int = 1000
) -> Scenario:
    """K distinct starts and K distinct goals in the start's component, drawn until solvable."""
    _check_flat(grid)
    cells = sorted(grid.reachable_from(grid.start))
    if agents > len(cells) - 1:
        raise ValueError(f"{agents} drones do not fit {len(cells)} connected free cells")
    movers = set(grid.movers_at(0))
    free = [c for c in cells if c not in movers]  # no drone starts where a mover stands
    if agents > len(free):
        raise ValueError(f"{agents} drones do not fit {len(free)} free start cells")
    rng = np.random.default_rng(seed)
    for _ in range(tries):
        starts = [free[int(i)] for i in rng.choice(len(free), agents, replace=False)]
        goals = [cells[int(i)] for i in rng.choice(len(cells), agents, replace=False)]
        if any(s == g for s, g in zip(starts, goals)):
            continue
        try:
            prioritized(grid, starts, goals, allow_wait)
            return Scenario(grid.with_start_goal(starts[0], goals[0]), tuple(starts), tuple(goals))
        except ValueError:  # NoPlan, or a pair only a hover reaches past the movers
            continue
    raise ValueError(f"no solvable {agents}-drone scenario on {grid.name or 'the map'}")


def load_scenario(
    map: GridMap | str | Path,
    scen: str | Path | None = None,
    agents: int | None = None,
    seed: int = 0,
    allow_wait: bool = False,
) -> Scenario:
    """The scenario of a map: its `agent:` lines, a `.scen` file's first K, or `random[:SEED]`."""
    if agents is not None and (
        isinstance(agents, bool) or not isinstance(agents, int) or agents < 1
    ):
        raise ValueError(f"agents must be a positive integer, got {agents!r}")
    text_scen = None if scen is None else str(scen)
    if text_scen is not None and (text_scen == RANDOM or text_scen.startswith(RANDOM + ":")):
        if agents is None:
            raise ValueError("a random scenario needs the number of drones (agents=K)")
        if text_scen != RANDOM:
            try:
                seed = int(text_scen.split(":", 1)[1])
            except ValueError:
                raise ValueError(
                    f"random scenario must be random:SEED, got {text_scen!r}"
                ) from None
        return random_scenario(load_map(map), agents, seed, allow_wait)
    if text_scen is not None:
        return _from_scen_file(map, Path(text_scen), agents)
    grid = load_map(map)
    pairs = list(grid.agents) or [(grid.start, grid.goal)]
    if agents is not None and agents > len(pairs):
        where = grid.name or "the map"
        raise ValueError(
            f"{where} names {len(pairs)} drone(s), {agents} asked for; "
            "add agent: lines or pass scen=FILE or scen='random'"
        )
    pairs = pairs[: agents or len(pairs)]
    return Scenario(grid, tuple(s for s, _ in pairs), tuple(g for _, g in pairs))


def _from_scen_file(map: GridMap | str | Path, path: Path, agents: int | None) -> Scenario:
    entries = parse_scen(read_text(path, "scenario"), str(path))
    if agents is not None:
        if agents > len(entries):
            raise ValueError(f"{path}: {len(entries)} agents in the file, {agents} asked for")
        entries = entries[:agents]
    first = entries[0]
    try:
        grid = load_map(map, first.start, first.goal)
    except ValueError as exc:
        raise ValueError(f"{path}:{first.line}: {exc}") from None
    starts: list[Cell] = []
    goals: list[Cell] = []
    for e in entries:
        if (e.width, e.height) != (grid.size, grid.size):
            raise ValueError(
                f"{path}:{e.line}: scenario is for a {e.width}x{e.height} map, "
                f"the map is {grid.size}x{grid.size}"
            )
        try:
            grid.check_agent(e.start, e.goal, zip(starts, goals))
        except ValueError as exc:
            raise ValueError(f"{path}:{e.line}: {exc}") from None
        starts.append(e.start)
        goals.append(e.goal)
    return Scenario(grid, tuple(starts), tuple(goals))
