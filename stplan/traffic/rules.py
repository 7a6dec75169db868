"""The rules of the lane-change policy: start distance, gap acceptance, braking.

Pure functions over :mod:`stplan.traffic.observation` types and :mod:`stplan.traffic.config`
settings; the state machine (:mod:`stplan.traffic.machine`) combines them. The readings and
thresholds are explained in ``docs/traffic_policy.md``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field


from typing import Sequence

from .braking import needed_decel
from .config import GapThresholds, PolicyConfig
from .observation import Neighbour
from .prediction import PathProfile, time_to_collision, travel

__all__ = ["LaneVerdict", "following_gap", "braking_point_gap", "approach_decel", "clear_gap_needed", "assess_lane",
           "Braking", "manoeuvre_braking", "lateral_clearance"]

_DT = 0.1  # time step of the predictions [s]


def _ahead(accel: float) -> float:
    """Acceleration a vehicle ahead is predicted with: its braking counts, its accelerating does not.

    The predictions are one-sided on purpose. SUMO's drivers (and real ones) vary their
    acceleration from step to step (driver imperfection ``sigma``): a single hard "dawdling"
    sample would otherwise predict a follower to fall back, or a leader to pull away, and
    open a gap that is not there (seen in a sweep: a follower closing at 10 m/s predicted to
    brake to the truck's speed, and an abort one step after the start).
    """
    return min(accel, 0.0) if math.isfinite(accel) else 0.0


def _behind(accel: float) -> float:
    """Acceleration a vehicle behind is predicted with: its accelerating counts, its braking does not."""
    return max(accel, 0.0) if math.isfinite(accel) else 0.0


def following_gap(v_lead: float, cfg: PolicyConfig) -> float:
    """Bumper gap [m] the truck keeps behind a leader driving at ``v_lead`` [m/s].

    The truck, reacting after ``follow_headway_s`` and braking at ``service_decel``, can
    stop behind a leader that brakes to a stop at ``leader_decel``: the safe gap of SUMO's
    Krauss drivers, ``v tau + v^2 / (2 b) - v^2 / (2 b_lead)``, never less than the time
    headway ``tau``, plus ``standstill_gap_m``. SUMO's car following drives the truck (its
    vType brakes at the service deceleration) at this gap or more behind any leader whose
    deceleration is at most ``leader_decel``, so a truck handed to SUMO here is not braked
    again.
    """
    vl = max(v_lead, 0.0)
    stop = vl * vl / (2.0 * cfg.service_decel) - vl * vl / (2.0 * cfg.leader_decel)
    return cfg.standstill_gap_m + vl * cfg.follow_headway_s + max(stop, 0.0)


def braking_point_gap(v: float, v_lead: float, cfg: PolicyConfig) -> float:
    """Gap to a slower leader at which the truck must start braking to stay behind it [m].

    Braking at ``cfg.plan_decel`` from ``v`` to ``v_lead`` [m/s] behind a leader at constant
    speed closes the gap by ``(v - v_lead)^2 / (2 plan_decel)`` (relative motion), and the
    braking must end at the following distance (:func:`following_gap`). Until the gap comes
    down to this point the truck can hold its speed and still choose not to change lanes.
    """
    dv = max(v - v_lead, 0.0)
    return dv * dv / (2.0 * cfg.plan_decel) + following_gap(v_lead, cfg)


def approach_decel(v: float, lead: Neighbour, cfg: PolicyConfig) -> float:
    """Deceleration [m/s^2] that brings the truck down to a slower leader's speed at the following gap.

    The leader is taken at the speed it is predicted to come down to (its braking over
    ``predict_accel_s``); braking at ``d`` from ``v`` to that speed closes the gap by
    ``(v - v_l)^2 / (2 d)``, which must leave :func:`following_gap`. 0 if the truck is not
    faster; inf if it is already inside the following gap.
    """
    _, vl = travel(lead.speed, _ahead(lead.accel), cfg.predict_accel_s, cfg.predict_accel_s)
    dv = v - vl
    if dv <= 0.0:
        return 0.0
    room = lead.gap - following_gap(vl, cfg)
    return math.inf if room <= 0.0 else dv * dv / (2.0 * room)


def lateral_clearance(ego_width: float, other: Neighbour, cfg: PolicyConfig) -> float:
    """Lateral offset of the truck's front from its start at which its body is clear of ``other`` [m]."""
    return (ego_width + other.width) / 2.0 + cfg.lateral_buffer_m


def clear_gap_needed(profile: PathProfile, x_front: float, v: float, lead: Neighbour, ego_width: float,
                     cfg: PolicyConfig, d_0: float = 1.0, margin_s: float | None = None) -> float:
    """Gap to the slower leader [m] a lane-change path needs now (the path-aware start distance).

    The truck's front, driving at ``v`` along ``profile`` from ``x_front`` (same frame),
    must be laterally clear of the leader's body ``cfg.clear_margin_s`` before it reaches
    the leader's rear, the leader predicted with its current acceleration
    (:func:`~stplan.traffic.prediction.travel`); ``d_0`` (eq 6's minimum distance) on top.
    ``margin_s`` replaces ``cfg.clear_margin_s`` (the smaller keep margin during the change).
    The rest of the body follows the front along the same path and reaches the leader
    later by more than it needs to reach the same offset (the truck is faster than the
    leader), so the front is the binding point. Inf if the path never clears the leader.
    """
    t_c = profile.time_to_offset(x_front, v, lateral_clearance(ego_width, lead, cfg))
    if not math.isfinite(t_c):
        return math.inf
    s_l, v_l = travel(lead.speed, _ahead(lead.accel), float(t_c), cfg.predict_accel_s)
    closing = max(v - v_l, 0.0)
    margin = cfg.clear_margin_s if margin_s is None else margin_s
    return max(v * t_c - s_l, 0.0) + closing * margin + d_0


@dataclass(frozen=True)
class LaneVerdict:
    """Predicted margins to the leader and follower of a lane the truck moves into."""

    ok: bool
    reason: str = ""  # the first violated threshold, "" if ok
    conflict_with: str = ""  # "leader" or "follower" when not ok
    vehicle: str = ""  # id of that vehicle
    margins: dict = field(default_factory=dict)  # leader_ttc_s, leader_headway_s, follower_ttc_s, follower_decel

    def to_dict(self) -> dict:
        return {"ok": self.ok, "reason": self.reason, "conflict_with": self.conflict_with, "vehicle": self.vehicle,
                **self.margins}


def _leader_margins(ld: Neighbour, v: float, t_in: float, t_out: float, thr: GapThresholds,
                    cfg: PolicyConfig) -> tuple[str, dict]:
    """Smallest predicted gap, TTC and headway behind ``ld`` over ``[t_in, t_out]`` (every 0.1 s)."""
    a, v0, gap = _ahead(ld.accel), ld.speed, ld.gap
    # the leader's prediction is travel(v0, a, t, predict_accel_s) written out (a <= 0), with what does not
    # depend on t taken out of the loop: the same arithmetic, without a call per sample (most of the cost)
    t_acc = min(cfg.predict_accel_s, v0 / -a) if a < 0.0 else cfg.predict_accel_s
    g_min, ttc_min, closes = math.inf, math.inf, False
    n = max(int((t_out - t_in) / _DT + 0.5), 0)
    for i in range(n + 1):
        t = t_in + i * _DT
        ta = t_acc if t_acc < t else t  # (min(t, t_acc))
        v_l = v0 + a * ta
        g = gap + (v0 * ta + 0.5 * a * ta * ta + v_l * (t - ta)) - v * t
        closing = v - v_l
        if g < g_min:
            g_min = g
        if closing > 1e-6:
            closes = True
            ttc = (0.0 if g < 0.0 else g) / closing  # (max(g, 0.0), signed zero and all)
            if ttc < ttc_min:
                ttc_min = ttc
    m = {"leader_min_gap_m": g_min, "leader_ttc_s": ttc_min, "leader_headway_s": g_min / max(v, 1e-6)}
    if g_min < thr.standstill_gap_m:
        return f"leader {ld.id} predicted at {g_min:.1f} m < {thr.standstill_gap_m:.1f} m", m
    if m["leader_headway_s"] < thr.headway_s and closes:  # a leader pulling away needs no headway
        return f"leader {ld.id} predicted at headway {m['leader_headway_s']:.2f} s < {thr.headway_s:.2f} s", m
    if ttc_min < thr.ttc_s:
        return f"leader {ld.id} predicted at TTC {ttc_min:.2f} s < {thr.ttc_s:.2f} s", m
    return "", m


def _follower_margins(fl: Neighbour, v: float, t_in: float, thr: GapThresholds, cfg: PolicyConfig) -> tuple[str, dict]:
    s_f, v_fol = travel(fl.speed, max(_behind(fl.accel), thr.follower_accel), float(t_in), cfg.predict_accel_s,
                        fl.max_speed + cfg.top_speed_margin)
    g = fl.gap + v * t_in - s_f
    closing = v_fol - v
    room = g - thr.standstill_gap_m
    decel = 0.0 if closing <= 0.0 else (math.inf if room <= 0.0 else closing * closing / (2.0 * room))
    m = {"follower_gap_m": g, "follower_ttc_s": time_to_collision(g, closing), "follower_decel": decel,
         "follower_headway_s": g / max(v_fol, 1e-6)}
    if g < thr.standstill_gap_m:
        return f"follower {fl.id} predicted at {g:.1f} m < {thr.standstill_gap_m:.1f} m", m
    if m["follower_headway_s"] < thr.follower_headway_s and closing > -1.0:  # nor does a follower falling back
        return f"follower {fl.id} predicted at headway {m['follower_headway_s']:.2f} s < {thr.follower_headway_s:.2f} s", m
    if thr.follower_safe_decel > 0.0 and closing > -1.0:
        safe = v_fol * thr.follower_headway_s + max(v_fol * v_fol - v * v, 0.0) / (2.0 * thr.follower_safe_decel)
        m["follower_safe_gap_m"] = safe
        if g < safe:
            return f"follower {fl.id} predicted at {g:.1f} m < its safe gap {safe:.1f} m", m
    if m["follower_ttc_s"] < thr.ttc_s:
        return f"follower {fl.id} predicted at TTC {m['follower_ttc_s']:.2f} s < {thr.ttc_s:.2f} s", m
    if decel > thr.follower_decel:
        return f"follower {fl.id} would need to brake at {decel:.1f} m/s^2 > {thr.follower_decel:.1f} m/s^2", m
    return "", m


def assess_lane(leader: Neighbour, follower: Neighbour, v: float, t_in: float, t_out: float,
                thr: GapThresholds, cfg: PolicyConfig) -> LaneVerdict:
    """Check the leader and follower of the lane the truck moves into, predicted ahead.

    Parameters
    ----------
    leader, follower : Neighbour
        Nearest vehicles ahead of / behind the truck in that lane (not present: no limit).
    v : float
        Truck speed over the manoeuvre [m/s].
    t_in, t_out : float
        From now, when the truck's footprint starts to occupy the lane and until when it
        must be checked (end of the manoeuvre plus ``cfg.after_change_s``) [s].
    thr : GapThresholds
        ``cfg.enter`` to start a change, ``cfg.keep`` during it.
    cfg : PolicyConfig

    Returns
    -------
    LaneVerdict
        The leader is checked over ``[t_in, t_out]`` (gap, time headway, TTC); the
        follower at ``t_in``, when it first sees the truck in its lane (gap, its time
        headway, TTC, and the deceleration it then needs to stay behind). The headway is
        required only of a vehicle that closes in: a leader pulling away and a follower
        falling back need the bumper gap only, since the gap grows.
    """
    margins: dict = {}
    if leader.present:
        reason, m = _leader_margins(leader, v, t_in, max(t_out, t_in), thr, cfg)
        margins.update(m)
        if reason:
            return LaneVerdict(False, reason, "leader", leader.id, margins)
    if follower.present:
        reason, m = _follower_margins(follower, v, t_in, thr, cfg)
        margins.update(m)
        if reason:
            return LaneVerdict(False, reason, "follower", follower.id, margins)
    return LaneVerdict(True, "", "", "", margins)


@dataclass(frozen=True)
class Braking:
    """Deceleration demand of the policy (the caller's roll model does the braking)."""

    decel: float = 0.0  # the command [m/s^2], >= 0 (jerk-limited where the policy drives the brakes)
    emergency: bool = False  # more than the service braking is needed
    cause: str = ""
    needed: float = 0.0  # the deceleration needed before capping and smoothing [m/s^2]; inf: braking alone cannot avoid it


def manoeuvre_braking(v: float, leaders: list[Neighbour], cfg: PolicyConfig, in_flight: Sequence[float] = (),
                      dt: float = 0.05, prev: float = 0.0, max_decel: float | None = None) -> Braking:
    """Braking for the leaders that bound the truck (during a manoeuvre, and in every mode for the lane's leader).

    For each leader (those the truck's body overlaps or is moving into) the deceleration that,
    after the air-brake lag and the jerk-limited rise, keeps the truck behind it with
    ``standstill_gap_m + keep.headway_s * v_lead`` (:func:`~stplan.traffic.braking.needed_decel`,
    the leader with its bounded braking trend); the largest counts. Below ``cfg.brake_onset``
    the truck does not brake yet (the needed rate grows as the gap shrinks, so braking starts
    smoothly at that rate). Up to ``cfg.service_decel`` it is service braking; above it (or
    above ``max_decel``, the friction the roll model gives on this road, default
    ``cfg.emergency_decel``) the truck brakes as hard as needed up to ``max_decel`` and the
    braking is an emergency, with its cause.
    ``decel`` is the demand before the jerk limit (:func:`~stplan.traffic.braking.smooth_decel`).
    """
    cap = cfg.emergency_decel if max_decel is None else min(max_decel, cfg.emergency_decel)
    need, cause = 0.0, ""
    for ld in leaders:
        if not ld.present:
            continue
        d = needed_decel(v, ld, cfg, in_flight, dt, prev)
        if d > need:
            need, cause = d, f"leader {ld.id} at {ld.gap:.1f} m, {ld.speed:.1f} m/s"
    if need < cfg.brake_onset:
        return Braking()  # mild enough to wait: braking later at this rate still stops in time
    if need <= min(cfg.service_decel, cap):
        return Braking(need, False, cause, need)
    return Braking(min(need, cap), True, cause, need)  # more than service braking, or than the road gives
