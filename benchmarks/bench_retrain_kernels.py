"""The shipped surrogate retrained over seeds and torch's CPU kernels: mean, spread, and the tolerance.

Run: .venv/bin/python benchmarks/bench_retrain_kernels.py [--seeds 0,1,2] [--capabilities native,avx2]
     [--out DIR] [--jobs 2] [--json]

torch picks its CPU kernels once at start-up (``ATEN_CPU_CAPABILITY`` forces a level; ``native``
here means "not forced", what torch picks on this CPU); the kernels round sums in a different
order, and hundreds of Adam epochs turn that into a different network
(``stplan/stability/train.py``, module docstring). The seed is a second source of the same
randomness. This command retrains the shipped model's recorded settings (``stplan stability
train`` on its dataset, its epochs and weights) for every seed x kernel, each in its own
process with one torch thread, and reports:

* per run: the regression RMSE on the runs that did not fail (test, off-grid, and off-grid on
  curved roads), the failure head's off-grid recall, the conformal q and off-grid coverage,
  the verdict agreement with physics and the false-safe rate on the verdict set (all of it
  and its curved candidates);
* per kernel: the mean and standard deviation over the seeds;
* the checks: on the shipped model's own kernel and seed the weights are identical
  (``weights_sha256``), and every run lies within :data:`TOLERANCE` of the goals
  (``docs/stability.md#seeds-and-cpu-kernels`` says why these bounds).

With ``--out DIR`` the models are kept, and a model already in ``DIR`` trained with the same
settings is read instead of retrained (``--fresh`` retrains anyway). A kernel this CPU lacks
falls back silently, so the kernel used is read back from ``training.cpu_capability``.
Each retrain of the curvature model takes 15-21 minutes here (the five-feature model's 6-10).
Exit code 1 if a check fails.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SHIPPED = REPO / "stplan" / "data" / "surrogate"

#: what every retrain must reach (the boundary's safety goals with a margin for 1000-run sets)
TOLERANCE = {
    "heldout_rmse_max": 0.015,   # regression off the grid, runs that did not fail (all roads and curved roads)
    "recall_min": 0.99,          # failure head, off-grid set (goal 99.5 %; 1 run = 0.2 %)
    "coverage_min": 0.98,        # conformal coverage off the grid (nominal 99 %)
    "false_safe_max": 0.003,     # verdict set, share of all candidates (all roads and curved roads)
    "agreement_min": 0.985,      # verdicts vs physics on the verdict set
}
COLUMNS = ("test_rmse", "heldout_rmse", "curved_rmse", "heldout_mape", "recall", "q", "coverage", "agreement", "false_safe",
           "curved_false_safe")


def figures(model_json: dict) -> dict:
    """The compared figures of one trained model (its model.json)."""
    s = model_json["metrics"]["sets"]
    t = model_json["training"]
    return {"seed": t["config"]["seed"], "cpu_capability": t.get("cpu_capability"),
            "weights_sha256": model_json["weights_sha256"], "best_epoch": t["best_epoch"], "epochs_run": t["epochs_run"],
            "seconds": t["seconds"], "test_rmse": s["test"]["regression"]["rmse"],
            "heldout_rmse": s["heldout"]["regression"]["rmse"], "heldout_mape": s["heldout"]["regression"]["mape"],
            "recall": s["heldout"]["failure"]["recall"], "q": model_json["conformal"]["q"],
            "coverage": s["heldout"]["conformal"]["coverage"], "agreement": s["verdict"]["boundary"]["agreement"],
            "false_safe": s["verdict"]["boundary"]["false_safe_rate"],
            "curved_rmse": s["heldout"]["by_curvature"]["curved"]["regression"]["rmse"],
            "curved_false_safe": s["verdict"]["by_curvature"]["curved"]["boundary"]["false_safe_rate"]}


def _command(cfg: dict, seed: int, out: Path) -> list[str]:
    cmd = [sys.executable, "-m", "stplan.cli", "stability", "train", "--data", str(SHIPPED / "ltr_dataset.parquet"),
           "--out", str(out), "--seed", str(seed), "--no-copy-data", "--no-progress", "--overwrite"]
    for key, opt in (("epochs", "--epochs"), ("lr", "--lr"), ("patience", "--patience"), ("batch_size", "--batch-size"),
                     ("dtype", "--dtype"), ("failure_weight", "--failure-weight"), ("early_stop", "--early-stop")):
        if key in cfg:
            cmd += [opt, str(cfg[key])]
    return cmd


def retrain(capability: str, seed: int, out: Path, cfg: dict, fresh: bool) -> dict:
    """Train (or read back) the shipped settings with ``seed`` under ``capability`` into ``out``."""
    done = out / "model.json"
    if done.is_file() and not fresh:
        doc = json.loads(done.read_text())
        same = {k: v for k, v in doc["training"]["config"].items() if k != "seed"} == {k: v for k, v in cfg.items() if k != "seed"}
        if same and doc["training"]["config"]["seed"] == seed:
            return figures(doc)
    env = dict(os.environ)
    env.pop("ATEN_CPU_CAPABILITY", None)
    if capability != "native":
        env["ATEN_CPU_CAPABILITY"] = capability
    proc = subprocess.run(_command(cfg, seed, out), env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          text=True)
    if proc.returncode != 0:
        raise SystemExit(f"training {capability} seed {seed} failed: {proc.stderr.strip().splitlines()[-1:]}")
    return figures(json.loads(done.read_text()))


def check(run: dict, ref: dict) -> list[str]:
    """The checks a retrain fails (empty: it agrees)."""
    bad = []
    if (run["cpu_capability"], run["seed"]) == (ref["cpu_capability"], ref["seed"]) and run["weights_sha256"] != ref["weights_sha256"]:
        bad.append("same kernel and seed as the shipped model but different weights")
    t = TOLERANCE
    for key, lim, worse in (("heldout_rmse", t["heldout_rmse_max"], lambda v, x: v > x),
                            ("curved_rmse", t["heldout_rmse_max"], lambda v, x: v > x),
                            ("curved_false_safe", t["false_safe_max"], lambda v, x: v > x),
                            ("recall", t["recall_min"], lambda v, x: v < x),
                            ("coverage", t["coverage_min"], lambda v, x: v < x),
                            ("false_safe", t["false_safe_max"], lambda v, x: v > x),
                            ("agreement", t["agreement_min"], lambda v, x: v < x)):
        if worse(run[key], lim):
            bad.append(f"{key} {run[key]:.4f} (limit {lim})")
    return bad


def summary(rows: list[dict]) -> dict:
    """Mean and standard deviation of :data:`COLUMNS` per kernel."""
    out = {}
    for cap in sorted({r["cpu_capability"] for r in rows}):
        sel = [r for r in rows if r["cpu_capability"] == cap]
        out[cap] = {c: (statistics.fmean(r[c] for r in sel), statistics.pstdev(r[c] for r in sel)) for c in COLUMNS}
        out[cap]["n"] = len(sel)
    return out


def _print(rows: list[dict], summ: dict, failures: dict) -> None:
    print("| kernel | seed | epochs (best) | s | test RMSE | off-grid RMSE | curved RMSE | off-grid MAPE % | recall | q | "
          "coverage | agreement | false-safe | curved false-safe | weights |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['cpu_capability']} | {r['seed']} | {r['epochs_run']} ({r['best_epoch']}) | {r['seconds']:.0f} | "
              f"{r['test_rmse']:.4f} | {r['heldout_rmse']:.4f} | {r['curved_rmse']:.4f} | {r['heldout_mape']:.2f} | "
              f"{r['recall']:.2%} | {r['q']:.4f} | {r['coverage']:.2%} | {r['agreement']:.2%} | {r['false_safe']:.2%} | "
              f"{r['curved_false_safe']:.2%} | {r['weights_sha256'][:12]} |")
    for cap, s in summ.items():
        print(f"| {cap} | mean ± sd of {s['n']} | | | " + " | ".join(
            f"{s[c][0]:.4f} ± {s[c][1]:.4f}" if c not in ("recall", "coverage", "agreement", "false_safe", "curved_false_safe")
            else f"{100 * s[c][0]:.2f} ± {100 * s[c][1]:.2f} %" for c in COLUMNS) + " | |")
    for k, bad in failures.items():
        print(f"{k}: " + ("within tolerance" if not bad else "OUTSIDE tolerance: " + "; ".join(bad)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="keep (and reuse) the retrained models here")
    ap.add_argument("--seeds", default="0,1,2", help="comma-separated seeds")
    ap.add_argument("--capabilities", default="native,avx2", help="comma-separated ATEN_CPU_CAPABILITY levels; native = not forced")
    ap.add_argument("--jobs", type=int, default=2, help="trainings at once (each uses one thread)")
    ap.add_argument("--fresh", action="store_true", help="retrain even where --out holds a model")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    shipped = json.loads((SHIPPED / "model.json").read_text())
    ref, cfg = figures(shipped), shipped["training"]["config"]
    jobs = [(cap, int(s)) for cap in args.capabilities.split(",") for s in args.seeds.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        root = args.out or Path(tmp)
        print(f"{len(jobs)} trainings ({args.jobs} at once) into {root} ...", file=sys.stderr, flush=True)
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            rows = list(pool.map(lambda j: retrain(j[0], j[1], root / f"{j[0]}_seed{j[1]}", cfg, args.fresh), jobs))
    failures = {f"{cap} seed {s}": check(r, ref) for (cap, s), r in zip(jobs, rows)}
    summ = summary(rows)
    if args.json:
        print(json.dumps({"shipped": ref, "rows": rows, "summary": summ, "tolerance": TOLERANCE, "failures": failures}, indent=2))
    else:
        _print(rows, summ, failures)
    return 1 if any(failures.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
