"""Plan-level evaluation: do the plans the planner commits hold in the roll model?

The candidate-level figures of :mod:`stplan.stability.evaluate` (coverage, false-safe rate)
are averages over the conditions. The planner does not choose at random: the cost and the
speed search pick the fastest, cheapest candidate the boundary admits, next to 0.9, where
the surrogate's error is largest. So this evaluation plans on held-out conditions the way a
user does (``Planner.plan_speed`` with the surrogate boundary and its physics fallback) and
drives each chosen candidate, at the chosen speed, through the physics boundary:

* ``unchecked``: the surrogate's choice alone (``Planner(check=False)``), what the planner
  committed before the plan-level check;
* ``checked``: the default planner, whose choice is driven in the roll model before it is
  committed (:mod:`stplan.plancheck`); its share of rejected plans is the goal (zero).

Conditions (:func:`plan_conditions`): a Latin hypercube over mu, speed, payload and the road
(a quarter straight, the rest with a radius log-uniform over [150, 2000] m, either side, the
change to either side), from a seed of its own, so none is a dataset row. Radii below the
surrogate's domain are judged by its physics fallback (both planners then agree). A surrogate
with the payload-CG input is planned over its own design instead (:func:`model_conditions`: its
CG range drawn per condition, its speeds with the ramp cap, radii down to its smallest), each
condition with the boundary, fallback and check at that CG.
"""
from __future__ import annotations

import math
import sys
import time
import warnings

import numpy as np
import pandas as pd

__all__ = ["PLAN_GOAL", "plan_conditions", "model_conditions", "evaluate_plans", "plan_rows", "summarise_plans", "plan_level_lines"]

#: name -> (comparison, target): the plan-level goal of docs/stability.md#goals
PLAN_GOAL = ("share of checked plans the roll model rejects", "<=", 0.0)
SEED = 2112  # the plan-level conditions' own seed (no dataset design uses it)
RANGES = {"mu": (0.2, 1.0), "speed_kmh": (50.0, 110.0), "payload_t": (0.0, 40.0)}
RADIUS_M = (150.0, 2000.0)  # radii of the curved conditions [m], log-uniform
STRAIGHT_SHARE = 0.25


def plan_conditions(n: int, seed: int = SEED, ranges: dict | None = None, radius_m: tuple[float, float] = RADIUS_M,
                    straight_share: float = STRAIGHT_SHARE, payload_cg_m: tuple[float, float] | None = None,
                    lateral_accel_max: float = 0.0) -> pd.DataFrame:
    """``n`` held-out planning conditions (SI units): mu, speed, payload_kg, road_curvature, lateral sign.

    ``ranges`` replaces some of :data:`RANGES` (``mu``, ``speed_kmh``, ``payload_t``: (low, high)).
    ``payload_cg_m`` = (low, high) adds a ``payload_cg_m`` column drawn uniformly in it (a
    surrogate with the CG input); ``lateral_accel_max`` > 0 caps a condition's speed at
    sqrt(A / |kappa|) (a ramp is planned at the speeds it is driven at), still stratified.
    """
    from scipy.stats import qmc

    rng = {**RANGES, **(ranges or {})}
    u = qmc.LatinHypercube(d=8, seed=seed).random(n) if payload_cg_m else qmc.LatinHypercube(d=7, seed=seed).random(n)
    lo, hi = np.array([rng[k][0] for k in RANGES]), np.array([rng[k][1] for k in RANGES])
    mu, v_kmh, load_t = (lo + u[:, :3] * (hi - lo)).T
    radius = radius_m[0] * (radius_m[1] / radius_m[0]) ** u[:, 3]
    straight = u[:, 4] < straight_share
    turn = np.where(u[:, 5] < 0.5, 1.0, -1.0)  # the road turns left / right
    kappa = np.where(straight, 0.0, turn / radius)
    side = np.where(u[:, 6] < 0.5, 1.0, -1.0)  # the change goes left / right
    if lateral_accel_max > 0.0:
        top = np.minimum(hi[1], 3.6 * np.sqrt(lateral_accel_max / np.maximum(np.abs(kappa), 1e-12)))
        v_kmh = lo[1] + u[:, 1] * np.maximum(top - lo[1], 0.0)
    out = pd.DataFrame({"mu": mu, "speed": v_kmh / 3.6, "payload_kg": load_t * 1000.0, "road_curvature": kappa,
                        "side": side})
    if payload_cg_m:
        out["payload_cg_m"] = payload_cg_m[0] + u[:, 7] * (payload_cg_m[1] - payload_cg_m[0])
    return out


def model_conditions(model, n: int, seed: int = SEED) -> pd.DataFrame:
    """The held-out conditions for ``model``: :func:`plan_conditions` over its dataset's design where it
    takes the payload CG (its CG range, speeds, ramp cap and smallest radius), the default ones otherwise."""
    design = ((getattr(model, "meta", None) or {}).get("dataset") or {}).get("design") or {}
    cg = design.get("payload_cg_range_m") or ()
    if "payload_cg_m" not in model.scaling.names or len(cg) != 2:
        return plan_conditions(n, seed)
    kmin = max(abs(k) for k in design["kappa_range"])
    return plan_conditions(n, seed, {"speed_kmh": tuple(design["speed_range_kmh"]), "mu": tuple(design["mu_range"]),
                                     "payload_t": tuple(design["payload_range_t"])},
                           (max(RADIUS_M[0], 1.0 / kmin), RADIUS_M[1]), payload_cg_m=tuple(cg),
                           lateral_accel_max=float(design.get("lateral_accel_max") or 0.0))


def _drive(physics, planner, plan) -> tuple[float, bool]:
    """LTR_max and verdict of ``plan``'s chosen candidate at its speed, in a fresh physics run (canonical frame)."""
    i = plan.chosen
    kappa = math.copysign(1.0, plan.lateral_offset) * plan.road_curvature
    v = physics.evaluate([planner.paths[i]], planner.ratios[i:i + 1], plan.mu, plan.speed, plan.payload_kg,
                         road_curvature=kappa)
    return float(v.ltr_max[0]), bool(v.feasible[0])


def _cg_of(cond) -> float | None:
    """The condition's payload CG [m] (None: the default rule)."""
    cg = getattr(cond, "payload_cg_m", math.nan)
    return None if cg is None or not math.isfinite(cg) else float(cg)


def _row(cond, unchecked, checked, physics) -> dict:
    """One condition: both planners' choices, speeds and what the roll model says of them."""
    off = abs(checked.paths[0].lateral_offset) * cond.side
    args = (cond.mu, cond.speed, cond.payload_kg)
    out = {"mu": cond.mu, "speed_kmh": cond.speed * 3.6, "payload_t": cond.payload_kg / 1000.0,
           "road_curvature": cond.road_curvature, "side": cond.side}
    if _cg_of(cond) is not None:
        out["payload_cg_m"] = _cg_of(cond)
    t0 = time.perf_counter()
    a = unchecked.plan_speed(*args, lateral_offset=off, road_curvature=cond.road_curvature)
    t1 = time.perf_counter()
    b = checked.plan_speed(*args, lateral_offset=off, road_curvature=cond.road_curvature)
    t2 = time.perf_counter()
    for name, p, planner in (("unchecked", a, unchecked), ("checked", b, checked)):
        ltr, ok = _drive(physics, planner, p) if p.chosen is not None else (math.nan, True)
        out.update({f"{name}_chosen": -1 if p.chosen is None else p.chosen, f"{name}_speed_kmh": p.speed * 3.6,
                    f"{name}_ltr_max": ltr, f"{name}_rejected": not ok, f"{name}_boundary": p.boundary})
    out.update(unchecked_s=t1 - t0, checked_s=t2 - t1)
    return out


def evaluate_plans(model, n: int = 1000, seed: int = SEED, progress: bool = True, conditions: pd.DataFrame | None = None) -> dict:
    """Plan ``n`` held-out conditions (or ``conditions``) with and without the plan-level check; the roll model's verdicts.

    Returns
    -------
    dict
        ``rows`` (a DataFrame, one row per condition), per planner the share of chosen plans the
        roll model rejects, the worst LTR_max, the plans made; the check's cost; ``goal``.
    """
    conds = model_conditions(model, n, seed) if conditions is None else conditions
    rows, check = plan_rows(model, conds, progress)
    return summarise_plans(rows, check, seed)


def plan_rows(model, conds: pd.DataFrame, progress: bool = False) -> tuple[pd.DataFrame, dict]:
    """One row per condition of ``conds`` (:func:`plan_conditions`' columns), and the check's counts and time."""
    from tqdm.auto import tqdm

    from stplan.cluster import load_cluster
    from stplan.planner import Planner
    from stplan.stability.boundary import OutOfDomainWarning, SurrogateBoundary
    from stplan.vehicle.boundary import PhysicsBoundary

    cluster = load_cluster()

    def planners(cg: float | None):
        """The two planners and the judging physics at one payload CG (the boundary, its fallback and the check share it)."""
        bound = SurrogateBoundary(model, fallback=PhysicsBoundary(payload_cg_m=cg), payload_cg_m=cg)
        return Planner(cluster, boundary=bound, check=False), Planner(cluster, boundary=bound), PhysicsBoundary(payload_cg_m=cg)

    default = planners(None)
    rows, checks = [], [default[1].checker]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutOfDomainWarning)  # a tight curve goes to the fallback: expected here
        for cond in tqdm(list(conds.itertuples(index=False)), desc="plan-level", unit="plan", file=sys.stderr,
                         disable=not progress, dynamic_ncols=True):
            cg = _cg_of(cond)
            trio = default if cg is None else planners(cg)
            if cg is not None:
                checks.append(trio[1].checker)
            rows.append(_row(cond, *trio))
    from stplan.plancheck import check_stats

    return pd.DataFrame(rows), check_stats(sum(c.calls for c in checks), sum(c.rejected for c in checks),
                                           sum(c.seconds for c in checks))


def summarise_plans(df: pd.DataFrame, check: dict, seed: int) -> dict:
    """The plan-level figures of :func:`plan_rows`' rows (``check``: the plan check's counts and time)."""
    in_domain = df["checked_boundary"].astype(str).str.startswith("surrogate").to_numpy()
    k = df["road_curvature"].abs().to_numpy()
    radii = 1.0 / k[k > 0] if (k > 0).any() else np.array([math.nan])
    out = {"conditions": len(df), "seed": seed, "in_surrogate_domain": int(in_domain.sum()), "rows": df,
           "straight": int((k == 0).sum()), "radius_m": [float(radii.min()), float(radii.max())]}
    for name in ("unchecked", "checked"):
        made = df[f"{name}_chosen"].to_numpy() >= 0
        rej = df[f"{name}_rejected"].to_numpy() & made
        ltr = df[f"{name}_ltr_max"].to_numpy()[made]
        out[name] = {"plans": int(made.sum()), "rejected": int(rej.sum()),
                     "rejected_share": float(rej.sum() / max(made.sum(), 1)),
                     "rejected_in_domain": int((rej & in_domain).sum()),
                     "worst_ltr_max": float(np.nanmax(ltr)) if ltr.size else math.nan,
                     "median_s": float(df[f"{name}_s"].median())}
    changed = (df["checked_chosen"] != df["unchecked_chosen"]) | (
        (df["checked_speed_kmh"] - df["unchecked_speed_kmh"]).abs() > 1e-6)
    slower = df["unchecked_speed_kmh"] - df["checked_speed_kmh"]
    out["changed"] = {"plans": int(changed.sum()), "speed_lost_kmh_mean": float(slower[changed].mean()) if changed.any() else 0.0,
                      "speed_lost_kmh_max": float(slower.max())}
    out["check"] = check
    op, target = PLAN_GOAL[1], PLAN_GOAL[2]
    value = out["checked"]["rejected_share"]
    out["goal"] = {"name": PLAN_GOAL[0], "op": op, "target": target, "value": value, "met": bool(value <= target)}
    return out


def plan_level_lines(rep: dict) -> list[str]:
    """The plan-level section of ``stplan stability evaluate``."""
    if not rep:
        return []
    lo, hi = rep["radius_m"]
    lines = [f"Plan level: {rep['conditions']} held-out conditions (seed {rep['seed']}; {rep['straight']} straight, the "
             f"rest on R {lo:.0f}-{hi:.0f} m, both sides, the speed search on; {rep['in_surrogate_domain']} inside the "
             "surrogate's domain, the rest judged by its physics fallback), each chosen plan driven in the roll model",
             f"  {'planner':<34}{'plans':>7}{'rejected':>10}{'share':>9}{'in domain':>11}{'worst LTR_max':>15}{'median s':>10}"]
    for name, title in (("unchecked", "surrogate alone (no check)"), ("checked", "surrogate + plan check (default)")):
        r = rep[name]
        lines.append(f"  {title:<34}{r['plans']:>7}{r['rejected']:>10}{100 * r['rejected_share']:>8.2f}%"
                     f"{r['rejected_in_domain']:>11}{r['worst_ltr_max']:>15.4f}{r['median_s']:>10.3f}")
    c, ch = rep["check"], rep["changed"]
    lines.append(f"  the check changed {ch['plans']} plans (speed lost: mean {ch['speed_lost_kmh_mean']:.1f} km/h, most "
                 f"{ch['speed_lost_kmh_max']:.1f} km/h); {c['checks']} checks, {c['rejected']} rejected, "
                 f"{c['ms_per_check']:.1f} ms per check")
    g = rep["goal"]
    lines.append(f"  goal: {g['name']} {g['op']} {g['target']:g}: {100 * g['value']:.2f} % {'met' if g['met'] else 'MISSED'}")
    return lines
