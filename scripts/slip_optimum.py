"""The best success rate any policy can reach on a slippery grid map, by value iteration.

    .venv/bin/python scripts/slip_optimum.py [--map paper10] [--slip 0 0.1 0.2] [--horizon 100]
                                             [--json FILE]

The grid MDP's own move rule (`mdp.grid_transition`) and slip rule (with probability p the move
is one of its two perpendicular moves, each p/2; `mdp.slip_action`): the probability of
reaching the goal from the map's start within `--horizon` moves under the policy that
maximises it. A collision ends the episode, an off-grid move holds the cell. It is the ceiling
for the stochastic section's greedy success on a slippery map (maps without movers only).
"""

from __future__ import annotations

import argparse
import sys

from dronenav_mj.io import write_json
from dronenav_mj.maps import load_map
from dronenav_mj.mdp import COLLISION, GOAL, PERPENDICULAR, grid_transition


def best_success(map_name: str, slip: float, horizon: int) -> float:
    """Max over policies of P(goal within `horizon` moves from the start) at slip `slip`."""
    grid = load_map(map_name)
    if grid.movers or grid.height:
        raise ValueError(f"{map_name}: slip_optimum handles flat maps without movers only")
    cells = [(x, y) for x in range(grid.size) for y in range(grid.size)]
    cells = [c for c in cells if c not in grid.obstacles]
    moves = {}
    for cell in cells:
        for action in range(4):
            branches = []
            for executed, weight in (
                (action, 1.0 - slip),
                (PERPENDICULAR[action][0], slip / 2),
                (PERPENDICULAR[action][1], slip / 2),
            ):
                outcome, nxt = grid_transition(grid, cell, executed, grid.goal)
                branches.append((weight, outcome, nxt))
            moves[cell, action] = branches
    value = {c: 0.0 for c in cells}
    for _ in range(horizon):
        nxt_value = {}
        for cell in cells:
            if cell == grid.goal:
                nxt_value[cell] = 1.0
                continue
            nxt_value[cell] = max(
                sum(
                    w * (1.0 if out == GOAL else 0.0 if out == COLLISION else value[n])
                    for w, out, n in moves[cell, action]
                )
                for action in range(4)
            )
        value = nxt_value
    return value[grid.start]


def main(argv: list[str] | None = None) -> int:
    """Print the table and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="paper10")
    parser.add_argument("--slip", type=float, nargs="+", default=[0.0, 0.1, 0.2])
    parser.add_argument("--horizon", type=int, default=100, help="moves an episode may take")
    parser.add_argument("--json", default=None, help="write {slip: best success} here")
    args = parser.parse_args(argv)
    try:
        if args.horizon < 1 or any(not 0.0 <= p <= 1.0 for p in args.slip):
            raise ValueError("--horizon must be >= 1 and every --slip in [0, 1]")
        figures = {str(p): best_success(args.map, p, args.horizon) for p in args.slip}
    except (ValueError, OSError) as exc:
        print(f"slip_optimum: {exc}", file=sys.stderr)
        return 2
    print(f"{args.map}, best success within {args.horizon} moves")
    for p, v in figures.items():
        print(f"  slip {p:<5} {v:.3f}")
    if args.json:
        write_json(args.json, {"map": args.map, "horizon": args.horizon, "best_success": figures})
    return 0


if __name__ == "__main__":
    sys.exit(main())
