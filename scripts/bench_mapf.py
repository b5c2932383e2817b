#!/usr/bin/env python
"""The multi-drone oracle: CBS against the joint-state optimum, its speed by map and K, and PyPI pymapf.

Sections: `tiny` checks CBS against the brute-force joint-state search on seeded tiny instances
(mismatches must be 0) and times both; `scale` runs CBS and prioritized planning on seeded random
scenarios of open10 and paper10 for each K; `pymapf` (when the package is importable) solves the
same scenarios with pymapf's CBS and checks its plans against this project's rules. pymapf
keeps an agent on its target and lets it wait anywhere, so it is timed against our CBS with
`allow_wait=True` (the nearest rules) and its plans are also checked without waits. Prints a
table and writes JSON with `--json FILE`.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

from dronenav_mj import mapf
from dronenav_mj.maps import load_map, random_map
from dronenav_mj.scenarios import load_scenario


def tiny(count: int) -> dict:
    rng = np.random.default_rng(0)
    done = mismatches = 0
    t_cbs = t_joint = 0.0
    while done < count:
        n = int(rng.integers(2, 5))
        grid = random_map(n, float(rng.choice([0.0, 0.2])), int(rng.integers(1 << 30)))
        cells = sorted(grid.reachable_from(grid.start))
        k = int(rng.integers(2, 4))
        if len(cells) < k + 1:
            continue
        starts = [cells[i] for i in rng.choice(len(cells), k, replace=False)]
        goals = [cells[i] for i in rng.choice(len(cells), k, replace=False)]
        if any(s == g for s, g in zip(starts, goals)):
            continue
        wait = bool(rng.integers(2))
        t0 = time.perf_counter()
        best = mapf.joint_optimum(grid, starts, goals, wait)
        t_joint += time.perf_counter() - t0
        if best is None:
            continue
        t0 = time.perf_counter()
        soc = mapf.cbs(grid, starts, goals, wait).sum_of_costs
        t_cbs += time.perf_counter() - t0
        mismatches += soc != best
        done += 1
    return {
        "instances": done,
        "mismatches": mismatches,
        "cbs_s": t_cbs,
        "joint_s": t_joint,
        "cbs_vs_joint_time": t_cbs / t_joint,
    }


def scale(maps: list[str], agents: list[int], scenarios: int, max_nodes: int) -> list[dict]:
    rows = []
    for name in maps:
        for k in agents:
            times, pp_times, nodes, ratios, solved = [], [], [], [], 0
            for s in range(scenarios):
                sc = load_scenario(name, f"random:{s}", k)
                t0 = time.perf_counter()
                try:
                    plan = mapf.cbs(sc.grid, sc.starts, sc.goals, max_nodes=max_nodes)
                    solved += 1
                    nodes.append(plan.expansions)
                except mapf.NoPlan:
                    plan = None
                times.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                pp = mapf.prioritized(sc.grid, sc.starts, sc.goals)
                pp_times.append(time.perf_counter() - t0)
                if plan is not None:
                    ratios.append(pp.sum_of_costs / plan.sum_of_costs)
            rows.append(
                {
                    "map": name,
                    "agents": k,
                    "scenarios": scenarios,
                    "cbs_solved": solved / scenarios,
                    "cbs_median_s": statistics.median(times),
                    "cbs_max_s": max(times),
                    "cbs_max_nodes": max(nodes, default=0),
                    "pp_median_s": statistics.median(pp_times),
                    "pp_soc_over_optimum": statistics.mean(ratios) if ratios else float("nan"),
                }
            )
    return rows


def with_pymapf(maps: list[str], agents: list[int], scenarios: int) -> list[dict] | str:
    try:
        from pymapf.algorithms.cbs import ConflictBasedSearch
        from pymapf.core.grid import GridMap as PGrid
        from pymapf.core.solver import Agent as PAgent
        from pymapf.core.solver import MAPFProblem
    except ImportError:
        return "pymapf not installed"
    rows = []
    for name in maps:
        grid = load_map(name)
        occ = grid.occupancy()  # [y, x]; pymapf cells are (row, col): use (y, x) directly
        pgrid = PGrid(occ.tolist())
        for k in agents:
            ours_t, theirs_t, same_soc, solved = 0.0, 0.0, 0, 0
            legal = {True: 0, False: 0}
            for s in range(scenarios):
                sc = load_scenario(name, f"random:{s}", k)
                problem = MAPFProblem(
                    pgrid,
                    [
                        PAgent(f"a{i}", (st[1], st[0]), (g[1], g[0]))
                        for i, (st, g) in enumerate(zip(sc.starts, sc.goals))
                    ],
                )
                t0 = time.perf_counter()
                sol = ConflictBasedSearch(max_expansions=20_000).solve(problem)
                theirs_t += time.perf_counter() - t0
                t0 = time.perf_counter()
                ours = mapf.cbs(sc.grid, sc.starts, sc.goals, allow_wait=True)
                ours_t += time.perf_counter() - t0
                if sol is None:
                    continue
                solved += 1
                paths = [[(c[1], c[0]) for c in sol.paths[f"a{i}"]] for i in range(k)]
                for hover in (True, False):
                    try:
                        mapf.check_plan(sc.grid, sc.starts, sc.goals, paths, allow_wait=hover)
                    except ValueError:
                        continue
                    legal[hover] += 1
                same_soc += sol.sum_of_costs == ours.sum_of_costs
            rows.append(
                {
                    "map": name,
                    "agents": k,
                    "scenarios": scenarios,
                    "pymapf_solved": solved,
                    "pymapf_s": theirs_t,
                    "ours_wait_s": ours_t,
                    "pymapf_vs_ours_time": theirs_t / ours_t,
                    "pymapf_plans_legal_with_hover": legal[True],
                    "pymapf_plans_legal_without_hover": legal[False],
                    "same_sum_of_costs": same_soc,
                }
            )
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tiny", type=int, default=60)
    p.add_argument("--maps", nargs="+", default=["open10", "paper10"])
    p.add_argument("--agents", type=int, nargs="+", default=[2, 4, 8])
    p.add_argument("--scenarios", type=int, default=10)
    p.add_argument("--max-nodes", type=int, default=20_000)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    out: dict = {"tiny": tiny(args.tiny)}
    t = out["tiny"]
    print(
        f"tiny: {t['instances']} instances, {t['mismatches']} mismatches vs joint search; "
        f"CBS {t['cbs_s']:.2f} s vs joint {t['joint_s']:.2f} s ({t['cbs_vs_joint_time']:.3f}x)"
    )
    out["scale"] = scale(args.maps, args.agents, args.scenarios, args.max_nodes)
    print(
        f"{'map':<9}{'K':>3}{'CBS solved':>12}{'median s':>10}{'max s':>9}{'max nodes':>11}"
        f"{'PP median s':>13}{'PP/opt SOC':>12}"
    )
    for r in out["scale"]:
        print(
            f"{r['map']:<9}{r['agents']:>3}{r['cbs_solved']:>12.2f}{r['cbs_median_s']:>10.4f}"
            f"{r['cbs_max_s']:>9.3f}{r['cbs_max_nodes']:>11}{r['pp_median_s']:>13.4f}"
            f"{r['pp_soc_over_optimum']:>12.3f}"
        )
    out["pymapf"] = with_pymapf(args.maps, args.agents, args.scenarios)
    if isinstance(out["pymapf"], str):
        print(out["pymapf"])
    else:
        for r in out["pymapf"]:
            print(
                f"pymapf {r['map']} K={r['agents']}: solved {r['pymapf_solved']}/{r['scenarios']}, "
                f"{r['pymapf_s']:.3f} s vs ours (hover) {r['ours_wait_s']:.3f} s "
                f"({r['pymapf_vs_ours_time']:.2f}x); legal under our rules: "
                f"{r['pymapf_plans_legal_with_hover']} with hover, "
                f"{r['pymapf_plans_legal_without_hover']} without; same SOC {r['same_sum_of_costs']}"
            )
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
