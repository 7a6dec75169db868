"""Safety and braking figures of a finished run, from its time series and events.

The truck's braking (peak, mean, time above the service braking, the stopping margin at its
capacity), the hard braking it caused behind it, its articulation (jackknife), its evasive
manoeuvres and SUMO's SSM device figures. Part of ``summary.json``
(:func:`sumo_bridge.summary.summarise`); the keys are described in ``summary_fields.json``.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from stplan.traffic import PolicyConfig

from .demand import truck_brake_capacity

__all__ = ["HARD_BRAKE_MPS2", "brake_onsets", "brakes_caused", "braking_figures", "articulation_figures",
           "evasion_figures", "ssm_figures", "min_of"]


def min_of(series) -> float:
    """The smallest non-missing value of a series (NaN: none)."""
    s = series.dropna()
    return float(s.min()) if len(s) else math.nan


def ssm_figures(run_dir: Path, truck_id: str | None = None) -> dict[str, Any]:
    """SUMO's SSM device on the truck: its worst TTC, DRAC and PET, and the conflicts it logged.

    ``truck_id``: only that truck's device (a fleet run equips the automated trucks too).
    """
    path = Path(run_dir) / "ssm.parquet"
    if not path.is_file():
        return {}
    import pandas as pd

    s = pd.read_parquet(path)
    if truck_id is not None:
        s = s[s["ego"] == truck_id]
    return {"ssm_min_ttc_s": min_of(s["min_ttc_s"]) if len(s) else math.nan,
            "ssm_max_drac_mps2": float(s["max_drac_mps2"].max()) if len(s) and s["max_drac_mps2"].notna().any() else math.nan,
            "ssm_min_pet_s": min_of(s["pet_s"]) if len(s) else math.nan, "ssm_conflicts": int(len(s))}


HARD_BRAKE_MPS2 = 4.0  # deceleration that counts as hard braking [m/s^2] (SUMO's default car decel is 4.5)
CAUSED_AFTER_S = 5.0  # braking this long after the manoeuvre still counts as caused by it [s]
CAUSED_HEADWAY_S = 3.0  # a follower farther behind the truck than this time headway is not braking for it [s]
BRAKE_MERGE_S = 1.0  # a vehicle's hard-braking steps closer than this are one braking episode [s]


def brake_onsets(ids, accel, threshold: float = HARD_BRAKE_MPS2) -> int:
    """Number of times a vehicle starts braking harder than ``threshold`` [m/s^2].

    ``ids`` and ``accel`` are per step (one vehicle per step, e.g. the current follower);
    an onset is a step below ``-threshold`` whose previous step was not, or had another
    vehicle, so a long braking counts once and a new follower counts anew.
    """
    return int(np.sum(_onsets(ids, accel, threshold)))


def _onsets(ids, accel, threshold: float = HARD_BRAKE_MPS2, time=None, merge_s: float = 0.0) -> np.ndarray:
    """Per step: True where a hard-braking onset of :func:`brake_onsets` happens.

    With ``time`` and ``merge_s``, an onset less than ``merge_s`` after a hard step of the
    same vehicle continues that episode (SUMO's Krauss drivers brake in pulses of a few
    steps at their maximum deceleration while they settle into a gap).
    """
    ids = np.asarray(ids, dtype=object)
    a = np.asarray(accel, dtype=float)
    hard = (a < -threshold) & np.array([bool(i) for i in ids], dtype=bool)
    prev_hard = np.r_[False, hard[:-1]]
    same = np.r_[False, ids[1:] == ids[:-1]]
    onset = hard & ~(prev_hard & same)
    if time is None or merge_s <= 0.0:
        return onset
    t = np.asarray(time, dtype=float)
    last: dict = {}
    for i in np.flatnonzero(hard):
        if onset[i] and t[i] - last.get(ids[i], -np.inf) < merge_s + 1e-9:
            onset[i] = False
        last[ids[i]] = t[i]
    return onset


def brakes_caused(setup, rec, df) -> float:
    """Hard-braking onsets of the truck's followers while its footprint is in the target lane.

    From the first step the truck's SUMO footprint occupies the target lane until
    :data:`CAUSED_AFTER_S` after the manoeuvre that brought it there ended (the change, or
    the abort back), by followers less than :data:`CAUSED_HEADWAY_S` behind it (one 116 m
    behind at 30 m/s braked in pulses for reasons of its own), one episode per vehicle while
    its hard steps are less than :data:`BRAKE_MERGE_S` apart (SUMO's drivers brake in pulses:
    one follower gave twelve onsets in 3 s). The target lane's followers count throughout; the origin lane's only
    while the footprint still overlaps that lane (once the truck has left it, the origin
    lane's follower brakes for the slower leader ahead of it, not for the truck: seen in a
    sweep, six onsets 80 m behind a truck that had completed its change). A run in which the
    truck never entered the target lane caused none: the target lane's own braking around a
    truck that stays in its lane is not the truck's doing.
    """
    if not len(df) or "target_follower_accel" not in df:
        return 0.0
    net, lane, width = setup.net, setup.sc.ego.lane, setup.geom.width
    y0 = net.lane_centres_y[lane]
    reach = net.lane_widths[lane] / 2.0 - width / 2.0
    inside = ((df["obs_y"] - y0).abs() > reach).to_numpy()
    if not inside.any():
        return 0.0
    t = df["time"].to_numpy(float)
    t_in = t[inside.argmax()]
    ends = sorted(e["time"] for e in rec.events if e["event"] in ("lane_change_end", "abort_end") and e["time"] >= t_in)
    t_out = (ends[0] if ends else t[-1]) + CAUSED_AFTER_S
    window = (df["time"] >= t_in) & (df["time"] <= t_out)
    w = df[window]
    in_origin = ((w["obs_y"] - y0).abs() < net.lane_widths[lane] / 2.0 + width / 2.0).to_numpy()
    n = 0
    for tag, where in (("origin", in_origin), ("target", np.ones(len(w), dtype=bool))):
        gap, v_f = w[f"{tag}_follower_gap"].to_numpy(float), w[f"{tag}_follower_speed"].to_numpy(float)
        near = gap <= np.maximum(CAUSED_HEADWAY_S * v_f, 10.0)
        ids = w[f"{tag}_follower_id"].fillna("").astype(str)
        n += int(np.sum(_onsets(ids, w[f"{tag}_follower_accel"], time=w["time"], merge_s=BRAKE_MERGE_S) & where & near))
    return float(n)


def _truck_accel(setup, df) -> np.ndarray:
    """The truck's acceleration per step [m/s^2]: SUMO's, or on a curve the roll model's where it drives.

    On a curved edge SUMO measures speeds in each lane's own positions, which run up to 1.2 %
    apart between lanes on the shipped curves (docs/sumo_notes.md#curved-roads): the step in
    which the truck's front crosses into the next lane shows a speed change of ~0.2 m/s that
    the truck does not make (a "deceleration" of 3-4 m/s^2). Where the roll model drives, its
    own speed is the truck's.
    """
    acc = df["obs_accel"].to_numpy(float)
    if setup.frame.straight or len(df) < 2:
        return acc[1:]
    model = df["state"].isin(["changing", "aborting", "done"]).to_numpy() & ~np.isnan(df["ref_y"].to_numpy(float))
    own = np.diff(df["speed"].to_numpy(float), prepend=np.nan) / setup.sc.simulation.step_s
    both = model & np.roll(model, 1)  # the model drove this step and the one before
    return np.where(both, own, acc)[1:]


BRAKING_MPS2 = 0.5  # the truck counts as braking while it decelerates harder than this [m/s^2]
LEADER_STOP_DECEL = PolicyConfig().leader_decel  # the stopping margin's leader brakes to a stop at this, as the policy assumes [m/s^2]


def braking_figures(setup, rec, df) -> dict[str, Any]:
    """The truck's braking: peak and mean deceleration, time above the service braking, the
    stopping margin at its capacity, and the hard braking it caused behind it."""
    sc = setup.sc
    acc = _truck_accel(setup, df) if len(df) > 1 else np.array([])
    dt = sc.simulation.step_s
    dec = -acc
    braking = dec > BRAKING_MPS2
    service = float(sc.policy.service_decel_mps2)
    cap = float(truck_brake_capacity(sc))
    out = {"max_decel_mps2": float(max(0.0, np.nanmax(dec))) if acc.size else math.nan,
           "mean_decel_mps2": float(np.mean(dec[braking])) if braking.any() else (0.0 if acc.size else math.nan),
           "braking_time_s": float(np.sum(braking) * dt) if acc.size else math.nan,
           "time_above_service_s": float(np.sum(dec > service + 0.05) * dt) if acc.size else math.nan,
           "brake_capacity_mps2": cap,
           "emergency_brakes": len(rec.events_of("emergency_braking")), "hard_brakes_caused": brakes_caused(setup, rec, df),
           "hard_brakes_caused_braking": _brakes_caused_braking(df, acc, service)}
    out["decel_over_capacity"] = out["max_decel_mps2"] / cap if cap > 0 and acc.size else math.nan
    out.update(_stopping_margin(sc, rec, df, cap))
    return out


def _own_leader(sc, df) -> tuple[np.ndarray, np.ndarray]:
    """Gap to and speed of the leader in the lane of the truck's front, per row (NaN: none)."""
    lane = df["lane"].to_numpy()
    gap = np.full(len(df), np.nan)
    speed = np.full(len(df), np.nan)
    for tag, idx in (("origin", sc.ego.lane), ("target", sc.target_lane)):
        m = lane == idx
        gap[m] = df[f"{tag}_leader_gap"].to_numpy(float)[m]
        speed[m] = df[f"{tag}_leader_speed"].to_numpy(float)[m]
    return gap, speed


def _stopping_margin(sc, rec, df, cap: float) -> dict[str, Any]:
    """The smallest distance that would be left to the leader if the truck braked to a stop at its
    capacity from any step (its leader braking to a stop at LEADER_STOP_DECEL), and the gap left
    at an actual stop. Negative: from that step on no braking could have avoided the leader."""
    out: dict[str, Any] = {"min_stopping_margin_m": math.nan, "min_stopping_margin_time_s": math.nan,
                           "stop_gap_m": math.nan}
    if not len(df) or "origin_leader_gap" not in df or cap <= 0:
        return out
    gap, v_l = _own_leader(sc, df)
    v = df["obs_speed"].to_numpy(float)
    margin = gap + np.nan_to_num(v_l) ** 2 / (2.0 * LEADER_STOP_DECEL) - v * v / (2.0 * cap)
    if np.isfinite(margin).any():
        i = int(np.nanargmin(margin))
        out.update(min_stopping_margin_m=float(margin[i]), min_stopping_margin_time_s=float(df["time"].iloc[i]) - rec.t_depart)
    stopped = np.flatnonzero((df["speed"].to_numpy(float) < 0.1) & np.isfinite(gap))
    if stopped.size:
        out["stop_gap_m"] = float(gap[stopped[0]])
    return out


def _brakes_caused_braking(df, acc, service: float) -> float:
    """Hard-braking onsets of the truck's follower in its own lane while the truck brakes harder than its
    service braking and for CAUSED_AFTER_S after, by followers less than CAUSED_HEADWAY_S behind it."""
    if not len(df) or acc.size == 0 or "origin_follower_accel" not in df:
        return 0.0
    t = df["time"].to_numpy(float)
    hard = np.r_[False, -acc > service + 0.05]
    if not hard.any():
        return 0.0
    window = np.zeros(len(df), dtype=bool)
    for th in t[hard]:
        window |= (t >= th) & (t <= th + CAUSED_AFTER_S)
    gap, v_f = df["origin_follower_gap"].to_numpy(float), df["origin_follower_speed"].to_numpy(float)
    near = gap <= np.maximum(CAUSED_HEADWAY_S * v_f, 10.0)
    ids = df["origin_follower_id"].fillna("").astype(str)
    on = _onsets(ids, df["origin_follower_accel"], time=df["time"], merge_s=BRAKE_MERGE_S)
    return float(np.sum(on & window & near))


def articulation_figures(sc, df) -> dict[str, Any]:
    """Peak articulation angle and rate (jackknife): the roll model's, 0 while it rests on a straight road."""
    if not len(df) or "articulation" not in df:
        return {"max_articulation_deg": math.nan, "max_articulation_rate_deg_s": math.nan}
    a = df["articulation"].to_numpy(float)
    rate = np.diff(a) / sc.simulation.step_s if len(a) > 1 else np.array([0.0])
    return {"max_articulation_deg": float(np.degrees(np.nanmax(np.abs(a)))),
            "max_articulation_rate_deg_s": float(np.degrees(np.nanmax(np.abs(rate)))) if rate.size else 0.0}


def evasion_figures(rec, df) -> dict[str, Any]:
    """Evasive manoeuvres (events evasion_start / evasion_end of the policy) and their LTR_max."""
    starts = rec.events_of("evasion_start")
    ends = rec.events_of("evasion_end")
    out: dict[str, Any] = {"evasions": len(starts), "evasion_ltr_max": math.nan}
    if not starts or not len(df):
        return out
    cols = ["ltr_tractor", "ltr_trailer", "ltr_total"]
    worst = math.nan
    t_last = float(df["time"].iloc[-1])
    for st in starts:
        t_e = next((e["time"] for e in ends if e["time"] >= st["time"]), t_last)
        w = df[(df["time"] >= st["time"]) & (df["time"] <= t_e)]
        if len(w):
            worst = float(np.nanmax([worst, min(float(w[cols].abs().max().max()), 1.0)]))
    out["evasion_ltr_max"] = worst
    return out
