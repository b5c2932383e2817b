"""Multi-agent path finding on a GridMap: the rules of the multi-drone world and its oracles.

MAPF's terms (Stern et al. 2019): all drones move at once, one step per time step; a *vertex
conflict* is two drones in one cell after a step, a *swap conflict* two drones exchanging
cells; a drone *disappears at its target*; the cost of a drone is its arrival time, a plan's
cost the *sum of costs* (its *makespan* the last arrival). As for one drone there is no wait
action: a drone holds its cell only by a move off the grid, so it can wait only in an edge
cell (`allow_wait=True` adds a hover everywhere). A path is the list of cells from start to
goal, one per time step, waits repeated.

`cbs` is Conflict-Based Search (Sharon et al. 2015), optimal in sum of costs; `prioritized`
plans drones one after another around the earlier ones (fast, complete for no instance, not
optimal); `joint_optimum` is a brute-force Dijkstra over joint states, for tiny instances.

Moving obstacles (`mover:` lines, `GridMap.movers_at`) count as pillars that move: a step that
meets a mover (its next cell, or a swap with it) is never taken, so every solver plans around
them in space and time.
"""

from __future__ import annotations

import heapq
import itertools
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dronenav_mj.maps import NEIGHBOURS, Cell, GridMap

VERTEX, SWAP = "vertex", "swap"
HOVER = len(NEIGHBOURS)
"""The action id of hovering in place (the last one, only with `allow_wait=True`)."""
Path = list[Cell]


class NoPlan(ValueError):
    """No plan was found within the solver's limits."""


@dataclass(frozen=True)
class Plan:
    """A conflict-free joint plan: one path per drone, and how it was found."""

    paths: tuple[tuple[Cell, ...], ...]
    solver: str
    optimal: bool
    expansions: int = 0

    @property
    def sum_of_costs(self) -> int:
        """Sum over the drones of their arrival times."""
        return sum(len(p) - 1 for p in self.paths)

    @property
    def makespan(self) -> int:
        """The last drone's arrival time."""
        return max(len(p) - 1 for p in self.paths)

    def to_dict(self) -> dict:
        """JSON-ready summary: sum_of_costs, makespan, paths ([x, y] per step), solver, optimal."""
        return {
            "sum_of_costs": self.sum_of_costs,
            "makespan": self.makespan,
            "paths": [[list(c) for c in p] for p in self.paths],
            "solver": self.solver,
            "optimal": self.optimal,
            "expansions": self.expansions,
        }


# ---------------------------------------------------------------- the rules


def can_hold(grid: GridMap, cell: Cell) -> bool:
    """Whether a drone can stay in `cell` for a step without hovering: an off-grid move exists."""
    x, y = cell
    return x == 0 or y == 0 or x == grid.size - 1 or y == grid.size - 1


def successors(
    grid: GridMap, cell: Cell, allow_wait: bool = False, t: int | None = None
) -> list[Cell]:
    """The cells a drone in `cell` can be in after one collision-free step (itself if it can wait).

    With `t`, the step taken at time t on a mover map: moves that meet a mover (its cell at
    t + 1, or a swap with it: `GridMap.mover_hit`) are left out, as pillars are.
    """
    out = list(grid.neighbours(cell))
    if allow_wait or can_hold(grid, cell):
        out.append(cell)
    if t is not None and grid.movers:
        out = [c for c in out if grid.mover_hit(cell, c, t) is None]
    return out


def step_conflicts(
    before: Sequence[Cell | None], after: Sequence[Cell | None]
) -> list[tuple[int, int, str]]:
    """Pairs (i, j, kind) of drones in a vertex or swap conflict in one step (None = gone)."""
    found = []
    for i, j in itertools.combinations(range(len(after)), 2):
        if after[i] is None or after[j] is None:
            continue
        if after[i] == after[j]:
            found.append((i, j, VERTEX))
        elif after[i] == before[j] and after[j] == before[i]:
            found.append((i, j, SWAP))
    return found


def at_time(path: Sequence[Cell], t: int) -> Cell | None:
    """A drone's cell at time t, None once it has disappeared at its target."""
    return path[t] if t < len(path) else None


def first_conflict(paths: Sequence[Sequence[Cell]]) -> tuple[int, int, str, int] | None:
    """The earliest conflict (i, j, kind, t) between the paths, or None."""
    found = conflicts(paths, 1)
    return found[0] if found else None


def conflicts(paths: Sequence[Sequence[Cell]], limit: int) -> list[tuple[int, int, str, int]]:
    """The earliest conflict (i, j, kind, t) of up to `limit` pairs of drones, earliest first."""
    horizon = max(len(p) for p in paths)
    found: dict[tuple[int, int], tuple[int, int, str, int]] = {}
    for t in range(1, horizon):
        before = [at_time(p, t - 1) for p in paths]
        after = [at_time(p, t) for p in paths]
        for i, j, kind in step_conflicts(before, after):
            found.setdefault((i, j), (i, j, kind, t))
            if len(found) == limit:
                return list(found.values())
    return list(found.values())


def count_conflicts(paths: Sequence[Sequence[Cell]]) -> int:
    """Number of conflicting pairs over all time steps (CBS's tie-break between equal costs)."""
    horizon = max(len(p) for p in paths)
    return sum(
        len(step_conflicts([at_time(p, t - 1) for p in paths], [at_time(p, t) for p in paths]))
        for t in range(1, horizon)
    )


def check_plan(
    grid: GridMap,
    starts: Sequence[Cell],
    goals: Sequence[Cell],
    paths: Sequence[Sequence[Cell]],
    allow_wait: bool = False,
) -> None:
    """ValueError unless every path is legal under the rules and the plan is conflict-free."""
    for k, (path, s, g) in enumerate(zip(paths, starts, goals)):
        if tuple(path[0]) != s or tuple(path[-1]) != g:
            raise ValueError(f"drone {k}: path does not run from {s} to {g}")
        if g in path[:-1]:
            raise ValueError(f"drone {k}: path passes its goal before it ends")
        for t, (a, b) in enumerate(zip(path, path[1:])):
            if tuple(b) not in successors(grid, tuple(a), allow_wait):
                raise ValueError(f"drone {k}: illegal step {a} -> {b}")
            hit = grid.mover_hit(tuple(a), tuple(b), t)
            if hit is not None:
                raise ValueError(f"drone {k}: step {a} -> {b} at t={t} meets mover {hit}")
    hit = first_conflict(paths)
    if hit is not None:
        i, j, kind, t = hit
        raise ValueError(f"drones {i} and {j}: {kind} conflict at t={t}")


def path_actions(grid: GridMap, path: Sequence[Cell], allow_wait: bool = False) -> list[int]:
    """The actions that fly a path: a move per step, a wait as an off-grid move (else hover)."""
    actions = []
    for (x0, y0), (x1, y1) in zip(path, path[1:]):
        if (x0, y0) != (x1, y1):
            actions.append(NEIGHBOURS.index((x1 - x0, y1 - y0)))
            continue
        off = [a for a, (dx, dy) in enumerate(NEIGHBOURS) if not grid.in_bounds((x0 + dx, y0 + dy))]
        if not off and not allow_wait:
            raise ValueError(f"a wait in {(x0, y0)}, which has no off-grid move")
        actions.append(off[0] if off else HOVER)
    return actions


# ---------------------------------------------------------------- one drone in space and time


def distances_to(grid: GridMap, goal: Cell) -> dict[Cell, int]:
    """Moves from every free cell to `goal` (the low level's exact heuristic)."""
    dist = {goal: 0}
    queue = deque([goal])
    while queue:
        cell = queue.popleft()
        for nxt in grid.neighbours(cell):
            if nxt not in dist:
                dist[nxt] = dist[cell] + 1
                queue.append(nxt)
    return dist


@dataclass(frozen=True)
class Constraints:
    """What one drone must not do: be in a cell at a time, or take a move arriving at a time."""

    vertex: frozenset[tuple[Cell, int]] = frozenset()
    edge: frozenset[tuple[Cell, Cell, int]] = frozenset()

    @property
    def horizon(self) -> int:
        """The last time step any constraint names."""
        return max((t for *_, t in itertools.chain(self.vertex, self.edge)), default=0)

    def add(self, vertex: tuple | None = None, edge: tuple | None = None) -> Constraints:
        """A copy with one more vertex or edge constraint."""
        return Constraints(
            self.vertex | ({vertex} if vertex else set()),
            self.edge | ({edge} if edge else set()),
        )


def space_time_astar(
    grid: GridMap,
    start: Cell,
    goal: Cell,
    constraints: Constraints,
    dist: dict[Cell, int],
    allow_wait: bool = False,
    avoid: frozenset[tuple[Cell, int]] = frozenset(),
) -> Path | None:
    """The earliest-arriving path that breaks no constraint (ties: fewest `avoid` cells), or None.

    On a mover map no step meets a mover (`successors` at its time); the movers' period L
    makes the search space (cell, time up to the last constraint, then time mod L) finite.
    """
    if start not in dist:
        return None
    horizon = constraints.horizon
    vertex, edge = constraints.vertex, constraints.edge
    timed = bool(grid.movers)
    period = grid.period

    def key_of(c: Cell, t: int) -> tuple[Cell, int]:
        # past the last constraint only the cell (and the movers' phase) matters
        if t <= horizon:
            return c, t
        return c, horizon + 1 + ((t - horizon - 1) % period if timed else 0)

    tie = itertools.count()
    best = {(start, 0): 0}
    parent: dict[tuple[Cell, int], tuple[Cell, int] | None] = {(start, 0): None}
    heap = [(dist[start], 0, 0, next(tie), start, 0)]
    while heap:
        _, bumps, _, _, cell, t = heapq.heappop(heap)
        key = key_of(cell, t)
        if best[key] < t:
            continue
        if cell == goal:
            path = []
            node: tuple[Cell, int] | None = key
            while node is not None:
                path.append(node[0])
                node = parent[node]
            return path[::-1]
        nt = t + 1
        for nxt in successors(grid, cell, allow_wait, t if timed else None):
            if (nxt, nt) in vertex or (cell, nxt, nt) in edge:
                continue
            nkey = key_of(nxt, nt)
            if best.get(nkey, 1 << 30) <= nt:
                continue
            best[nkey] = nt
            parent[nkey] = key
            nbumps = bumps + ((nxt, nt) in avoid)
            heapq.heappush(heap, (nt + dist[nxt], nbumps, -nt, next(tie), nxt, nt))
    return None


# ---------------------------------------------------------------- solvers


def _plans_for(grid: GridMap, goals: Sequence[Cell]) -> list[dict[Cell, int]]:
    return [distances_to(grid, g) for g in goals]


def cbs(
    grid: GridMap,
    starts: Sequence[Cell],
    goals: Sequence[Cell],
    allow_wait: bool = False,
    max_nodes: int = 20_000,
) -> Plan:
    """Conflict-Based Search: a plan of minimum sum of costs (NoPlan past `max_nodes`)."""
    dists = _plans_for(grid, goals)
    k = len(starts)
    root_cons = tuple(Constraints() for _ in range(k))
    root_paths = []
    for i in range(k):
        path = space_time_astar(grid, starts[i], goals[i], root_cons[i], dists[i], allow_wait)
        if path is None:
            raise NoPlan(f"drone {i}: goal {goals[i]} is not reachable from {starts[i]}")
        root_paths.append(path)
    tie = itertools.count()
    root = tuple(root_paths)
    heap = [(_soc(root), count_conflicts(root), next(tie), root_cons, root)]
    expanded = 0
    problem = (grid, starts, goals, dists, allow_wait)
    while heap:
        *_, cons, paths = heapq.heappop(heap)
        found = conflicts(paths, LOOKAHEAD)
        if not found:
            return Plan(tuple(tuple(p) for p in paths), "cbs", True, expanded)
        expanded += 1
        if expanded > max_nodes:
            break
        # split on a cardinal conflict (both children cost more) when one of the first few is
        cost = _soc(paths)
        best: tuple[int, list] | None = None
        for i, j, kind, t in found:
            children = [_branch(problem, cons, paths, agent, kind, t) for agent in (i, j)]
            rise = sum(c is None or _soc(c[1]) > cost for c in children)
            if best is None or rise > best[0]:
                best = (rise, children)
            if rise == 2:
                break
        assert best is not None
        for child in best[1]:
            if child is not None:
                child_cons, child_paths = child
                key = (_soc(child_paths), count_conflicts(child_paths), next(tie))
                heapq.heappush(heap, (*key, child_cons, child_paths))
    raise NoPlan(f"CBS found no plan within {max_nodes} nodes")


LOOKAHEAD = 8
"""Conflicts of a node that CBS tries (both children each) looking for a cardinal one."""


def _branch(
    problem: tuple, cons: tuple, paths: tuple, agent: int, kind: str, t: int
) -> tuple[tuple, tuple] | None:
    """The child that forbids `agent` its side of a conflict, replanned; None if it has no path."""
    grid, starts, goals, dists, allow_wait = problem
    path = paths[agent]
    if kind == VERTEX:
        new = cons[agent].add(vertex=(path[t], t))
    else:
        new = cons[agent].add(edge=(path[t - 1], path[t], t))
    others = frozenset((c, u) for m, p in enumerate(paths) if m != agent for u, c in enumerate(p))
    replanned = space_time_astar(
        grid, starts[agent], goals[agent], new, dists[agent], allow_wait, others
    )
    if replanned is None:
        return None
    return cons[:agent] + (new,) + cons[agent + 1 :], paths[:agent] + (replanned,) + paths[
        agent + 1 :
    ]


def _soc(paths: Sequence[Sequence[Cell]]) -> int:
    return sum(len(p) - 1 for p in paths)


def prioritized(
    grid: GridMap,
    starts: Sequence[Cell],
    goals: Sequence[Cell],
    allow_wait: bool = False,
    restarts: int = 20,
    seed: int = 0,
) -> Plan:
    """Prioritized planning: drones in order (then shuffled orders), each around the earlier ones."""
    dists = _plans_for(grid, goals)
    k = len(starts)
    rng = np.random.default_rng(seed)
    order = list(range(k))
    for attempt in range(restarts + 1):
        paths: list[Path | None] = [None] * k
        for agent in order:
            cons = _reservations([p for p in paths if p is not None])
            paths[agent] = space_time_astar(
                grid, starts[agent], goals[agent], cons, dists[agent], allow_wait
            )
            if paths[agent] is None:
                break
        else:
            return Plan(tuple(tuple(p) for p in paths), "prioritized", False, attempt)  # type: ignore[arg-type]
        order = [int(a) for a in rng.permutation(k)]
    raise NoPlan(f"prioritized planning found no plan in {restarts + 1} orders")


def _reservations(paths: Sequence[Path]) -> Constraints:
    vertex = {(p[t], t) for p in paths for t in range(1, len(p))}
    edge = {(p[t], p[t - 1], t) for p in paths for t in range(1, len(p))}
    return Constraints(frozenset(vertex), frozenset(edge))


def solve(
    grid: GridMap,
    starts: Sequence[Cell],
    goals: Sequence[Cell],
    allow_wait: bool = False,
    max_nodes: int = 20_000,
) -> Plan:
    """The CBS optimum when CBS finishes within `max_nodes`, else a prioritized plan."""
    try:
        return cbs(grid, starts, goals, allow_wait, max_nodes)
    except NoPlan:
        return prioritized(grid, starts, goals, allow_wait)


def joint_optimum(
    grid: GridMap,
    starts: Sequence[Cell],
    goals: Sequence[Cell],
    allow_wait: bool = False,
    max_states: int = 2_000_000,
) -> int | None:
    """Minimum sum of costs by Dijkstra over joint states (tiny instances only); None if none.

    A joint state is every drone's cell (None once gone) and, on a mover map, the movers' phase.
    """
    timed = bool(grid.movers)
    start = (0, tuple(starts))
    best = {start: 0}
    tie = itertools.count()
    heap = [(0, next(tie), start)]
    while heap:
        cost, _, (phase, state) = heapq.heappop(heap)
        if cost > best[(phase, state)]:
            continue
        if all(c is None for c in state):
            return cost
        active = [c for c in state if c is not None]
        at = phase if timed else None
        options = [successors(grid, c, allow_wait, at) if c is not None else [None] for c in state]
        for after in itertools.product(*options):
            if step_conflicts(state, after):
                continue
            cells = tuple(None if c == g else c for c, g in zip(after, goals))
            nxt = ((phase + 1) % grid.period, cells)
            ncost = cost + len(active)
            if ncost < best.get(nxt, 1 << 30):
                if len(best) >= max_states:
                    raise NoPlan(f"joint search passed {max_states} states")
                best[nxt] = ncost
                heapq.heappush(heap, (ncost, next(tie), nxt))
    return None


__all__ = [
    "HOVER",
    "Constraints",
    "NoPlan",
    "Plan",
    "can_hold",
    "cbs",
    "check_plan",
    "first_conflict",
    "joint_optimum",
    "path_actions",
    "prioritized",
    "solve",
    "space_time_astar",
    "step_conflicts",
    "successors",
]
