"""The LTR_max dataset: closed-loop lane changes of the embedded roll model, on straight and curved roads.

Each row is one closed-loop run: the preview driver tracks the path-cluster path of one
weight ratio (w1 = 1, w2 = ratio) at constant speed, with friction mu and semitrailer
payload, on a road of constant curvature (0: the straight road); the target is LTR_max over
the run (the largest of the tractor, trailer and whole-vehicle |LTR|, capped at 1; paper
eq 17 and docs/paper_readings.md#r9-ltr).

Road curvature (issue 14). The feature is kappa_rel [1/m], the road curvature signed
relative to the change (+ = the change goes to the inside of the curve;
:mod:`stplan.stability.features`). The cluster's paths change to the left (lateral offset
> 0), so each run is simulated with ``road_curvature`` = kappa_rel (+ = the road turns left):
kappa_rel > 0 is a left change in a left curve, < 0 a left change in a right curve, which the
mirror symmetry of the roll model makes the same run as a right change in a left curve. The
column ``road_curvature`` keeps the value the simulation was given.

Design (paper section 4.1.1 used 1472 TruckSim runs; the grid reproduces that count per
curvature; docs/paper_readings.md#r20-ltr-dataset):

* ``grid``: the full factorial 4 mu x 4 speeds x 4 payloads x the cluster's 23 ratios
  = 1472 runs, mu in [0.2, 1.0], speed in [50, 110] km/h, payload in [0, 40] t, equally
  spaced, end points included, repeated at each of ``grid_kappa``: the straight road and
  the shipped alignments' curves, 1/800 and 1/600 1/m, both ways (5 x 1472 = 7360 runs).
* ``heldout``: an off-grid set, a scrambled Latin hypercube (``scipy.stats.qmc``) over
  (mu, speed, payload, curvature, ratio index) with the same bounds: continuous mu, speed,
  payload, a curvature stratum (below) and a stratified draw of the cluster's ratios (only
  the cluster's paths exist, and only they are ever queried by the planner). It measures
  generalisation between grid nodes, which the random test split of a grid cannot.
* ``train``: more training rows, a Latin hypercube of the same kind (``n_train``, three times
  the paper's grid by default). The grid alone has four levels of each condition, and the
  planner queries the continuous conditions between them: with the grid only, the
  regression error off the grid was twice that on the grid's test split (docs/stability.md).
  Grid and ``train`` rows form the pool that the 7:3 train / test split cuts.
* ``calib``: a second, independent Latin hypercube of the same kind, used only for the
  conformal quantile and the failure threshold (see :mod:`stplan.stability.train` for
  why the calibration rows must be off-grid too).
* ``verdict``: ``n_verdict`` Latin-hypercube conditions (mu, speed, payload, curvature), each
  with *every* cluster ratio, as the planner queries them: the verdict agreement with the
  physics boundary is measured on these rows only.
* The curvature of an off-grid row: the Latin hypercube's curvature coordinate u in [0, 1)
  puts a share ``straight_share`` (u below it) at exactly 0, the straight road, so that it
  stays as densely sampled as before curvature came in; the rest maps linearly onto
  ``kappa_range`` = [-1/500, 1/500] 1/m, continuous. Stratified like the other coordinates.
* The four Latin hypercubes use the children of ``SeedSequence(seed)`` in the order
  heldout, calib, train, verdict.

Failed runs. The truck can leave its path (rear axle more than
``stplan.boundary.TRACKING_LIMIT_M`` = 0.5 m off it: ``off_path``; more than 3 m: ``diverged``),
jackknife (articulation > 30 deg) or roll over. The roll model then reports ``ltr_max = 1``; the run stays in the data with its ``status``
and the ``failed`` flag, and its target is 1: for the boundary a lost or jackknifed
truck is as unsafe as one that lifts its wheels, and dropping those rows would teach
the surrogate that the most dangerous corner of the domain is empty (it would
extrapolate a low LTR there). ``unsafe`` marks rows with ltr_max >= 0.9.

Columns: ``sample_id, design, ratio_index, mu, speed [m/s], speed_kmh, payload_kg,
kappa_rel [1/m], road_curvature [1/m], w1, w2, ltr_max, ltr_tractor, ltr_trailer, ltr_total,
ltr_rear_axle, ltr_bound_by, wheel_lift, max_cross_track [m], max_ay_tractor [m/s^2], saturated,
status, reason, failed, failure, unsafe, condition``. ``failure`` = ``failed`` or ``wheel_lift`` (a wheel left the
road, LTR = 1, even where the run went on): the surrogate's classification target; the
regression target is ``ltr_max`` on the other rows.
"""
from __future__ import annotations

import math
import platform
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from stplan.errors import InputError
from stplan.io import atomic_path, atomic_write_json
from stplan.stability.features import KAPPA_REL_MAX, KAPPA_REL_MAX_ANY, relative_curvature
from stplan.units import kmh_to_mps, t_to_kg

__all__ = ["DatasetDesign", "design_table", "generate_dataset", "write_dataset", "read_dataset", "dataset_paths", "DEFAULT_DESIGN",
           "curvature_bucket"]


@dataclass(frozen=True)
class DatasetDesign:
    """Where the runs are placed."""

    mu_range: tuple[float, float] = (0.2, 1.0)  # [-]
    speed_range_kmh: tuple[float, float] = (50.0, 110.0)  # [km/h]
    payload_range_t: tuple[float, float] = (0.0, 40.0)  # [t]
    kappa_range: tuple[float, float] = (-KAPPA_REL_MAX, KAPPA_REL_MAX)  # kappa_rel of the off-grid rows [1/m]
    grid: tuple[int, int, int] = (4, 4, 4)  # levels of (mu, speed, payload); x the cluster's ratios
    # kappa_rel levels the grid is repeated at [1/m]: straight, the shipped alignments' R = 800 and 600 m, both ways
    grid_kappa: tuple[float, ...] = (0.0, 1 / 800, -1 / 800, 1 / 600, -1 / 600)
    straight_share: float = 0.25  # share of the off-grid rows on the straight road (kappa_rel = 0) [-]
    # the payload's CG height of the off-grid rows, drawn uniformly in this range [m] (the grid keeps the default
    # rule's); () = the default rule everywhere and no payload_cg_m column (a six-feature dataset)
    payload_cg_range_m: tuple[float, ...] = ()
    # the largest steady lateral acceleration v^2 |kappa_rel| of an off-grid row [m/s^2]: on a tight curve the
    # speed range ends where a truck can drive it (a ramp at R 150 m: 76 km/h at 3 m/s^2); 0 = the full box
    lateral_accel_max: float = 0.0
    n_heldout: int = 2000  # off-grid Latin-hypercube runs for evaluation
    n_calib: int = 2000  # off-grid Latin-hypercube runs for the conformal quantile and the failure threshold
    n_train: int = 4416  # off-grid Latin-hypercube runs added to the training pool (three times the paper's grid)
    n_verdict: int = 200  # off-grid conditions x every ratio, for the verdict agreement with physics
    seed: int = 0  # seed of the Latin hypercube

    def to_json(self) -> dict:
        return asdict(self)


DEFAULT_DESIGN = DatasetDesign()


def _check_design(design: DatasetDesign) -> tuple[np.ndarray, np.ndarray]:
    """The (lo, hi) condition bounds in SI units (mu, speed, payload, kappa_rel), or an InputError."""
    nm, nv, npay = design.grid
    no_grid = (nm, nv, npay) == (0, 0, 0)  # off-grid designs only (a calibration set)
    if (min(nm, nv, npay) < 1 and not no_grid) or min(design.n_heldout, design.n_calib, design.n_train, design.n_verdict) < 0:
        raise InputError(f"bad design sizes: grid {design.grid}, heldout {design.n_heldout}, calib {design.n_calib}, "
                         f"train {design.n_train}, verdict {design.n_verdict}")
    lo = np.array([design.mu_range[0], kmh_to_mps(design.speed_range_kmh[0]), t_to_kg(design.payload_range_t[0]),
                   design.kappa_range[0]])
    hi = np.array([design.mu_range[1], kmh_to_mps(design.speed_range_kmh[1]), t_to_kg(design.payload_range_t[1]),
                   design.kappa_range[1]])
    if np.any(hi < lo) or lo[0] <= 0 or lo[1] <= 0 or lo[2] < 0:
        raise InputError("design ranges must be increasing with mu > 0, speed > 0, payload >= 0")
    kappas = np.asarray(design.grid_kappa, dtype=float)
    if max(abs(lo[3]), abs(hi[3])) > KAPPA_REL_MAX_ANY or kappas.size == 0 or np.any(np.abs(kappas) > KAPPA_REL_MAX_ANY):
        raise InputError(f"design curvatures must lie within +-{KAPPA_REL_MAX_ANY:g} 1/m (radius 150 m), "
                         f"got range {design.kappa_range} and grid {design.grid_kappa}")
    if not 0.0 <= design.straight_share <= 1.0:
        raise InputError(f"straight_share must be in [0, 1], got {design.straight_share}")
    _check_cg(design)
    if not (math.isfinite(design.lateral_accel_max) and design.lateral_accel_max >= 0.0):
        raise InputError(f"lateral_accel_max must be >= 0 m/s^2 (0: no cap), got {design.lateral_accel_max}")
    return lo, hi


def _check_cg(design: DatasetDesign) -> None:
    """The CG range: empty (the default rule), or (lo, hi) inside the roll model's (1.25, 2.6] m."""
    from stplan.limits import PAYLOAD_CG

    r = design.payload_cg_range_m
    if r == ():
        return
    if len(r) != 2 or not (PAYLOAD_CG.lo < r[0] <= r[1] <= PAYLOAD_CG.hi):
        raise InputError(f"payload_cg_range_m must be () or (lo, hi) within {PAYLOAD_CG.text()}, got {r}")


def design_table(ratios: np.ndarray, design: DatasetDesign = DEFAULT_DESIGN) -> pd.DataFrame:
    """The conditions of every run (no simulation): grid rows then the off-grid designs, SI units."""
    ratios = np.asarray(ratios, dtype=float)
    lo, hi = _check_design(design)
    levels = [np.linspace(lo[k], hi[k], n) if n > 1 else np.array([0.5 * (lo[k] + hi[k])])
              for k, n in enumerate(design.grid)]
    kappa, mu, v, p, r = np.meshgrid(np.asarray(design.grid_kappa, dtype=float), *levels, np.arange(ratios.size),
                                     indexing="ij")
    grid = pd.DataFrame({"design": "grid", "ratio_index": r.ravel(), "mu": mu.ravel(), "speed": v.ravel(),
                         "payload_kg": p.ravel(), "kappa_rel": kappa.ravel()})
    if design.payload_cg_range_m:
        grid["payload_cg_m"] = default_cg(grid["payload_kg"].to_numpy())
    rows = [grid] if min(design.grid) > 0 else []  # grid (0, 0, 0): the off-grid designs only
    seeds = np.random.SeedSequence(design.seed).spawn(4)
    for name, count, ss in (("heldout", design.n_heldout, seeds[0]), ("calib", design.n_calib, seeds[1]),
                            ("train", design.n_train, seeds[2])):
        if count:
            rows.append(_lhs_rows(name, count, ss, lo, hi, ratios.size, design))
    if design.n_verdict:
        cond = _lhs_rows("verdict", design.n_verdict, seeds[3], lo, hi, ratios.size, design)
        rows.append(cond.loc[cond.index.repeat(ratios.size)].assign(
            ratio_index=np.tile(np.arange(ratios.size), design.n_verdict), condition=np.repeat(np.arange(design.n_verdict), ratios.size)))
    df = pd.concat(rows, ignore_index=True)
    df.insert(0, "sample_id", np.arange(len(df)))
    # the condition a verdict row belongs to (its 23 rows share it); -1 elsewhere
    df["condition"] = df["condition"].fillna(-1).astype(int) if "condition" in df.columns else -1
    df["speed_kmh"] = df["speed"] * 3.6
    df["w1"] = 1.0
    df["w2"] = ratios[df["ratio_index"].to_numpy()]
    return df


def default_cg(payload_kg) -> np.ndarray:
    """The default rule's payload CG height per payload [m] (:func:`stplan.vehicle.make_params`)."""
    from stplan.vehicle import make_params

    return np.array([make_params(float(v)).payload_cg_m for v in np.asarray(payload_kg, dtype=float)])


def _lhs_rows(name: str, count: int, seed, lo: np.ndarray, hi: np.ndarray, n_ratios: int,
              design: DatasetDesign) -> pd.DataFrame:
    """``count`` scrambled Latin-hypercube rows over (mu, speed, payload, curvature stratum, ratio stratum[, CG]).

    With ``design.lateral_accel_max`` the speed coordinate spans, at each row's curvature, from the
    lowest speed to the lower of the highest and sqrt(a_max / |kappa_rel|): a tight curve is sampled
    at the speeds it can be driven at, still stratified in the coordinate.
    """
    from scipy.stats import qmc

    cg = bool(design.payload_cg_range_m)
    u = qmc.LatinHypercube(d=6 if cg else 5, rng=np.random.default_rng(seed)).random(count)
    x = lo[:3] + u[:, :3] * (hi[:3] - lo[:3])  # qmc.scale refuses a degenerate (fixed) range
    # the curvature coordinate: its lowest share is the straight road, the rest spans the range uniformly
    share = design.straight_share
    curved = (u[:, 3] - share) / max(1.0 - share, 1e-12)
    kappa = np.where(u[:, 3] < share, 0.0, lo[3] + curved * (hi[3] - lo[3]))
    if design.lateral_accel_max > 0.0:
        top = np.minimum(hi[1], np.sqrt(design.lateral_accel_max / np.maximum(np.abs(kappa), 1e-12)))
        x[:, 1] = lo[1] + u[:, 1] * np.maximum(top - lo[1], 0.0)
    df = pd.DataFrame({"design": name, "ratio_index": np.minimum((u[:, 4] * n_ratios).astype(int), n_ratios - 1),
                       "mu": x[:, 0], "speed": x[:, 1], "payload_kg": x[:, 2], "kappa_rel": kappa})
    if cg:
        c_lo, c_hi = design.payload_cg_range_m
        df["payload_cg_m"] = c_lo + u[:, 5] * (c_hi - c_lo)
    return df


def generate_dataset(cluster=None, design: DatasetDesign = DEFAULT_DESIGN, driver=None, chunk: int = 256,
                     progress: bool = True) -> tuple[pd.DataFrame, dict]:
    """Simulate every run of the design with the batched roll model.

    Parameters
    ----------
    cluster : PathCluster, optional
        Candidate paths (default the shipped cluster).
    design : DatasetDesign
    driver : DriverConfig, optional
        Default: the roll model's default driver (the one every planner uses).
    chunk : int
        Runs per batch call. Runs are sorted by speed first, so a batch holds runs of
        similar duration (a batch integrates until its slowest run ends).
    progress : bool
        tqdm bar on stderr.

    Returns
    -------
    (DataFrame, dict)
        The table (columns in the module docstring) and its metadata.
    """
    from stplan.cluster import load_cluster
    from stplan.vehicle import DEFAULT_DRIVER

    t0 = time.perf_counter()
    cluster = load_cluster() if cluster is None else cluster
    driver = DEFAULT_DRIVER if driver is None else driver
    paths = cluster.paths()
    df = design_table(np.asarray(cluster.ratios), design)
    # the road curvature in the path's frame that makes the change kappa_rel (sign x sign = 1: the same map back)
    offsets = np.array([p.lateral_offset for p in paths])[df["ratio_index"].to_numpy()]
    df["road_curvature"] = relative_curvature(df["kappa_rel"].to_numpy(), offsets)
    cols, sim_seconds = _simulate(df, paths, driver, chunk, progress)
    for k, v in cols.items():
        df[k] = pd.Series(v, dtype="string") if v.dtype == object else v
    df["failed"] = df["status"] != "ok"
    # the truck could not follow the path or did not stay upright: the classification target
    df["failure"] = df["failed"] | df["wheel_lift"]
    # a failed run is unsafe whatever the LTR trace said before it ended (module docstring)
    df.loc[df["failed"], "ltr_max"] = 1.0
    df["ltr_max"] = df["ltr_max"].clip(upper=1.0)
    df["unsafe"] = df["ltr_max"] >= 0.9
    meta = _metadata(cluster, design, driver, df, time.perf_counter() - t0, sim_seconds, chunk)
    return df, meta


#: BatchResult attribute -> dataset column
_RESULT_COLUMNS = {"ltr_max": "ltr_max", "ltr_tractor_max": "ltr_tractor", "ltr_trailer_max": "ltr_trailer",
                   "ltr_total_max": "ltr_total", "ltr_rear_axle_max": "ltr_rear_axle", "max_cross_track": "max_cross_track",
                   "max_ay_tractor": "max_ay_tractor", "wheel_lift": "wheel_lift", "saturated": "saturated",
                   "ltr_bound_by": "ltr_bound_by", "status": "status", "reason": "reason"}
_TEXT = ("ltr_bound_by", "status", "reason")
_FLAGS = ("wheel_lift", "saturated")


def _simulate(df: pd.DataFrame, paths, driver, chunk: int, progress: bool) -> tuple[dict, float]:
    """Every run of ``df`` in batches of ``chunk``: the result columns and the seconds spent simulating."""
    from tqdm.auto import tqdm

    from stplan.vehicle import simulate_lane_changes

    n = len(df)
    order = np.lexsort((df["ratio_index"].to_numpy(), df["speed"].to_numpy()))
    cols = {c: np.empty(n, dtype=object if c in _TEXT else bool if c in _FLAGS else float) for c in _RESULT_COLUMNS.values()}
    sim_seconds = 0.0
    with tqdm(total=n, desc="LTR dataset", unit="run", file=sys.stderr, disable=not progress, dynamic_ncols=True) as bar:
        for s in range(0, n, chunk):
            idx = order[s:s + chunk]
            sub = df.iloc[idx]
            ts = time.perf_counter()
            cg = sub["payload_cg_m"].to_numpy() if "payload_cg_m" in sub.columns else None  # (None: the default rule)
            res = simulate_lane_changes([paths[i] for i in sub["ratio_index"]], sub["speed"].to_numpy(),
                                        sub["mu"].to_numpy(), sub["payload_kg"].to_numpy(), driver=driver,
                                        keep_series=False, road_curvature=sub["road_curvature"].to_numpy(),
                                        payload_cg_m=cg)
            sim_seconds += time.perf_counter() - ts
            for attr, col in _RESULT_COLUMNS.items():
                cols[col][idx] = getattr(res, attr)
            bar.update(len(idx))
    return cols, sim_seconds


def _metadata(cluster, design, driver, df, seconds, sim_seconds, chunk) -> dict:
    from stplan import __version__
    from stplan.vehicle import MODEL_HASH, MODEL_VERSION

    counts = df.groupby(["design", "status"]).size()
    bucket = curvature_bucket(df["kappa_rel"].to_numpy())
    by_curve = df.assign(bucket=bucket).groupby("bucket")
    cmeta = dict(getattr(cluster, "metadata", {}) or {})
    return {
        "kind": "stplan-ltr-dataset",
        "roll_model_hash": MODEL_HASH,
        "roll_model_version": MODEL_VERSION,
        "design": design.to_json(),
        "seed": design.seed,
        "n_rows": int(len(df)),
        "n_grid": int((df["design"] == "grid").sum()),
        "n_heldout": int((df["design"] == "heldout").sum()),
        "n_calib": int((df["design"] == "calib").sum()),
        "n_train": int((df["design"] == "train").sum()),
        "n_verdict": int((df["design"] == "verdict").sum()),
        "status_counts": {f"{d}/{s}": int(c) for (d, s), c in counts.items()},
        "unsafe_share": float(df["unsafe"].mean()),
        "road_curvature": {
            "feature": "kappa_rel [1/m] = road curvature (+ = turns left) x sign(lateral offset of the path) "
                       "(+ = the change goes to the inside of the curve)",
            "simulated": "the cluster's paths change left, so simulate_lane_changes(..., road_curvature=kappa_rel)",
            "grid_levels": [float(k) for k in design.grid_kappa],
            "rows": {str(k): int(v) for k, v in by_curve.size().items()},
            "failure_share": {str(k): float(v) for k, v in by_curve["failure"].mean().items()},
            "unsafe_share": {str(k): float(v) for k, v in by_curve["unsafe"].mean().items()},
        },
        "ltr_max_range": [float(df["ltr_max"].min()), float(df["ltr_max"].max())],
        "driver": asdict(driver),
        "ratios": [float(r) for r in cluster.ratios],
        "cluster": {k: cmeta[k] for k in cmeta if not isinstance(cmeta[k], (list, dict)) or k in ("settings",)},
        "target": "ltr_max = max(|LTR_tractor|, |LTR_trailer|, |LTR_total|) over the run, capped at 1; 1 for failed runs",
        "failed_runs": "status != ok (diverged / jackknife / rollover / off_path): kept, target 1, flag failed",
        "failure": "failed or wheel_lift: the classification target; regression on the other rows",
        "timing": {"seconds": seconds, "simulation_seconds": sim_seconds, "runs_per_second": len(df) / max(sim_seconds, 1e-9),
                   "chunk": chunk},
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "versions": {"stplan": __version__, "numpy": np.__version__, "pandas": pd.__version__,
                     "python": platform.python_version()},
    }


def curvature_bucket(kappa_rel) -> np.ndarray:
    """``"straight"`` (kappa_rel = 0), ``"inside"`` (> 0: the change goes to the inside of the curve) or ``"outside"``."""
    k = np.asarray(kappa_rel, dtype=float)
    return np.where(k == 0.0, "straight", np.where(k > 0.0, "inside", "outside"))


def dataset_paths(out) -> tuple[Path, Path]:
    """The parquet and metadata files :func:`write_dataset` writes for ``out``."""
    out = Path(out)
    if out.suffix != ".parquet":
        out = out.with_suffix(".parquet") if out.suffix else out / "ltr_dataset.parquet"
    return out, out.with_suffix(".json")


def write_dataset(df: pd.DataFrame, meta: dict, out) -> tuple[Path, Path]:
    """Write ``<out>`` (parquet) and its metadata ``<out stem>.json`` beside it, atomically.

    Both files are written to temporary names first; the metadata is renamed into place
    after the table, so an interrupted write leaves the earlier pair (or a new table with
    the earlier metadata, never half a file).
    """
    out, meta_path = dataset_paths(out)
    meta = {"kind": "stplan-ltr-dataset", **meta}
    with atomic_path(meta_path) as tmp_meta:
        atomic_write_json(tmp_meta, meta)
        with atomic_path(out) as tmp:
            df.to_parquet(tmp, index=False)
    return out, meta_path


def read_dataset(path) -> tuple[pd.DataFrame, dict]:
    """Read a dataset parquet and its metadata JSON (``{}`` if absent)."""
    import json

    from stplan.errors import ArtefactError

    path = Path(path)
    if path.is_dir():
        path = path / "ltr_dataset.parquet"
    if not path.is_file():
        raise InputError(f"dataset {path} does not exist (make one with `stplan stability dataset --out {path}`)")
    try:
        df = pd.read_parquet(path)
    except Exception as exc:  # pyarrow raises several types for a bad file
        raise ArtefactError(f"{path} is not a readable parquet file ({type(exc).__name__})") from None
    meta_path = path.with_suffix(".json")
    meta = {}
    if meta_path.is_file():
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise ArtefactError(f"{meta_path} is not valid JSON ({exc})") from None
    return df, meta
