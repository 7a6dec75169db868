"""Plan-level evaluation on a condition set of your choice, in parallel: chosen plans driven in the roll model.

Run: .venv/bin/python benchmarks/eval_plan_level.py --conditions 1000 [--seed 2112] [--mu 0.33 0.95]
     [--speed-kmh 67 110] [--payload-t 36 40] [--radius-m 500 2000] [--straight-share 0.25] [--workers 2]
     [--out rows.parquet]

The default set is that of ``stplan stability evaluate`` (its plan-level section); the options
narrow it, e.g. to the heavy trucks where the surrogate alone most often chose a plan that the
roll model rejects. Each condition is planned twice with the shipped surrogate (and its physics
fallback), with and without the plan-level check (stplan.plancheck), with the speed search on,
and each chosen plan is driven at its speed in the roll model. Prints the plan-level table.
"""
from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pandas as pd

from stplan.plancheck import check_stats
from stplan.stability.plan_level import RADIUS_M, SEED, STRAIGHT_SHARE, plan_conditions, plan_level_lines, plan_rows, summarise_plans


def _chunk(conds: pd.DataFrame) -> tuple[pd.DataFrame, dict]:
    from stplan.stability.artefact import load_model

    return plan_rows(load_model(None), conds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--conditions", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=SEED)
    ap.add_argument("--mu", type=float, nargs=2, default=None)
    ap.add_argument("--speed-kmh", type=float, nargs=2, default=None)
    ap.add_argument("--payload-t", type=float, nargs=2, default=None)
    ap.add_argument("--radius-m", type=float, nargs=2, default=RADIUS_M)
    ap.add_argument("--straight-share", type=float, default=STRAIGHT_SHARE)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=None, help="write the rows (one per condition) as parquet here")
    a = ap.parse_args()
    ranges = {k: tuple(v) for k, v in {"mu": a.mu, "speed_kmh": a.speed_kmh, "payload_t": a.payload_t}.items() if v}
    conds = plan_conditions(a.conditions, a.seed, ranges, tuple(a.radius_m), a.straight_share)
    parts = np.array_split(np.arange(len(conds)), max(a.workers, 1) * 4)
    with ProcessPoolExecutor(max_workers=max(a.workers, 1)) as pool:
        done = list(pool.map(_chunk, [conds.iloc[p] for p in parts if p.size]))
    rows = pd.concat([d for d, _ in done], ignore_index=True)
    check = check_stats(*(sum(c[k] for _, c in done) for k in ("checks", "rejected", "seconds")))
    rep = summarise_plans(rows, check, a.seed)
    print(f"conditions: {ranges or 'the default set'}, radius {a.radius_m[0]:g}-{a.radius_m[1]:g} m, "
          f"straight share {a.straight_share:g}", file=sys.stderr)
    print("\n".join(plan_level_lines(rep)))
    if a.out:
        rows.to_parquet(a.out, index=False)


if __name__ == "__main__":
    main()
