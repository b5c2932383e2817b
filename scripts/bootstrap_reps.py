"""How many bootstrap resamples the report's intervals need for stable third digits.

.venv/bin/python scripts/bootstrap_reps.py [--json FILE] [--draws 20]

For score sets shaped like the report's (10 runs of path ratios, held-out success rates and
episodes to solve, drawn once from a fixed seed), the 95% IQM interval is computed with
`--draws` different bootstrap seeds at each resample count; the table shows the spread of its
ends across seeds, relative to the score range, and how many distinct values they take when
rounded to three digits (1 = stable). Percentile ends of a bootstrap of few runs sit on a
lattice of attainable IQMs, so some ends flip between two lattice points at any count.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from dronenav_mj.stats import interval_estimates

REPS = (1_000, 2_000, 5_000, 10_000, 20_000, 50_000, 100_000)


def score_sets() -> dict[str, np.ndarray]:
    """Three 10-run score sets like the report's, from a fixed seed."""
    rng = np.random.default_rng(7)
    return {
        "path ratio": np.where(rng.random(10) < 0.2, 10.0, 1 + rng.integers(0, 4, 10) * 0.09),
        "held-out success": rng.binomial(40, 0.7, 10) / 40,
        "episodes to solve": rng.integers(100, 2001, 10).astype(float),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", default=None, help="also write the table as JSON")
    parser.add_argument("--draws", type=int, default=20, help="bootstrap seeds per count")
    args = parser.parse_args()
    rows = []
    print(f"{'scores':<18} {'reps':>7} {'sd lo':>8} {'sd hi':>8} {'lo@3':>5} {'hi@3':>5} {'ms':>6}")
    for name, scores in score_sets().items():
        scale = float(np.ptp(scores)) or 1.0
        for reps in REPS:
            t0 = time.perf_counter()
            ends = np.array(
                [
                    interval_estimates(scores, reps=reps, seed=k)["iqm"][1:]
                    for k in range(args.draws)
                ]
            )
            ms = (time.perf_counter() - t0) / args.draws * 1e3
            rel = ends / scale
            row = {
                "scores": name,
                "reps": reps,
                "sd_lo": float(rel[:, 0].std()),
                "sd_hi": float(rel[:, 1].std()),
                "distinct_lo_3dp": len(set(np.round(rel[:, 0], 3))),
                "distinct_hi_3dp": len(set(np.round(rel[:, 1], 3))),
                "ms_per_interval": ms,
            }
            rows.append(row)
            print(
                f"{name:<18} {reps:>7} {row['sd_lo']:>8.5f} {row['sd_hi']:>8.5f} "
                f"{row['distinct_lo_3dp']:>5} {row['distinct_hi_3dp']:>5} {ms:>6.0f}"
            )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"draws": args.draws, "rows": rows}, fh, indent=2)


if __name__ == "__main__":
    main()
