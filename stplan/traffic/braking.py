"""Braking maths of the policy: the deceleration a leader asks for, with the air-brake lag.

Pure functions over :mod:`stplan.traffic.observation` types (``docs/traffic_policy.md#emergencies``):

* :func:`leader_braking` - the braking a leader is predicted with: its trend, released at once
  when its measured acceleration shows it has stopped braking, extrapolated for a bounded time
  (``leader_brake_horizon_s``);
* :func:`min_gap` - the smallest bumper gap to that leader if the truck, after the commands
  already in flight (the lag) and the jerk-limited rise, brakes at a constant ``d`` to a stop;
* :func:`needed_decel` - the smallest ``d`` that keeps that gap at or above the keep margin
  (bisection: the smallest gap grows with ``d``);
* :func:`smooth_decel` - the jerk-limited command.

Model of the truck's brakes: a pure dead time ``brake_lag_s`` (a command acts that much later),
then the commanded deceleration; the command rises at ``brake_jerk`` at most. A jerk-limited rise
from ``c0`` to ``d`` reaches the same speed as a step to ``d`` delayed by ``(d - c0) / (2 jerk)``
(the distance differs by ``(d - c0)^3 / (24 jerk^2)``, 5 cm for a 5 m/s^2 rise), which is how it
enters the maths.
"""
from __future__ import annotations

import math
from typing import Sequence

from .config import PolicyConfig
from .observation import Neighbour
from .prediction import time_to_collision, travel

__all__ = ["FULL_BRAKE_DEMAND", "brake_demand", "measured_braking", "leader_braking", "min_gap", "needed_decel", "smooth_decel", "stopping_distance"]

_D_MAX = 30.0  # upper end of the search for the needed deceleration [m/s^2]; beyond: inf
_BISECT = 14  # bisection steps (resolution < 2e-3 m/s^2: finer than any threshold or command needs)
# a need below this is reported as 0 when a closed-form bound shows it (_clearly_mild): below the
# smallest threshold the policy compares a need with (release_need 0.3, brake_onset 1.0 m/s^2) [m/s^2]
_MILD = 0.25


def leader_braking(lead: Neighbour) -> float:
    """Deceleration [m/s^2] >= 0 a leader is predicted to keep for ``leader_brake_horizon_s``.

    Its acceleration trend (``Neighbour.accel``, :class:`~stplan.traffic.prediction.AccelTrend`),
    except that a leader whose measured acceleration of this step (``Neighbour.accel_now``) is
    braking less is taken at that value: the trend releases slowly (1 s time constant) and read
    -4.5 m/s^2 for a leader that had stopped braking (issue 24: 36 emergency brakes where
    0.4 m/s^2 was needed). Braking counts, accelerating does not (one-sided, as the gap checks).
    """
    a = lead.accel if math.isfinite(lead.accel) else 0.0
    if math.isfinite(lead.accel_now):
        a = max(a, lead.accel_now)
    return max(-a, 0.0)


def _lag_phase(v: float, in_flight: Sequence[float], lag: float, dt: float) -> tuple[float, float, float]:
    """(time, distance, speed) of the truck at the end of the dead time: the commands in flight act.

    ``in_flight[i]`` is the deceleration acting over ``[i dt, (i + 1) dt)``; the lag not covered
    by them is coasting at the speed reached (conservative for a truck that is not braking yet).
    """
    s, u, t = 0.0, v, 0.0
    for a in in_flight:
        if t >= lag - 1e-9:
            break
        h = min(dt, lag - t)
        ta = min(h, u / a) if a > 0.0 else h
        s += u * ta - 0.5 * max(a, 0.0) * ta * ta
        u = max(u - max(a, 0.0) * ta, 0.0)
        t += h
    if t < lag:
        s += u * (lag - t)
        t = lag
    return t, s, u


def _truck_at(t: float, t1: float, s1: float, v1: float, d: float) -> tuple[float, float]:
    """(distance, speed) at ``t >= t1`` braking at ``d`` from ``(s1, v1)`` at ``t1`` to a stop."""
    if d <= 0.0:
        return s1 + v1 * (t - t1), v1
    tau = min(t - t1, v1 / d)
    return s1 + v1 * tau - 0.5 * d * tau * tau, v1 - d * tau


def _lag_min_gap(gap: float, v: float, lead: Neighbour, cfg: PolicyConfig, in_flight: Sequence[float], dt: float,
                 t0: float) -> float:
    """Smallest gap during the dead time (at the slices' ends: the commands in flight do not depend on ``d``)."""
    b, horizon = leader_braking(lead), cfg.leader_brake_horizon_s
    ts = sorted({*(i * dt for i in range(1, len(in_flight) + 1) if i * dt < t0), t0})
    return min(gap + travel(lead.speed, -b, t, horizon)[0] - _lag_phase(v, in_flight, t, dt)[1] for t in ts)


def _leader_travel(v0: float, b: float, horizon: float):
    """``t -> travel(v0, -b, t, horizon)`` (the leader braking at ``b >= 0``), its constants worked out once.

    The same arithmetic as :func:`~stplan.traffic.prediction.travel` (so the same floats), without
    its checks and its call per time: :func:`_min_gap_after` evaluates it about ten times a call.
    """
    a = -b
    t_acc = min(horizon, v0 / b) if b > 0.0 else horizon  # (travel: min(min(t, horizon), v0 / -a))

    def at(t: float) -> tuple[float, float]:
        ta = t_acc if t_acc < t else t  # (min(t, t_acc))
        v_end = v0 + a * ta
        return v0 * ta + 0.5 * a * ta * ta + v_end * (t - ta), v_end

    return at


def _min_gap_after(gap: float, lead: Neighbour, d: float, cfg: PolicyConfig, t0: float, s0: float, u0: float,
                   prev: float, floor: float = -math.inf) -> float:
    """Smallest gap from the end of the dead time on (truck at ``(s0, u0)`` at ``t0``), braking at ``d``.

    Once a gap below ``floor`` is found, that gap is returned (a caller that only asks whether the
    smallest gap reaches ``floor`` has its answer, and the rest is not evaluated).
    """
    b, horizon = leader_braking(lead), cfg.leader_brake_horizon_s
    leader = _leader_travel(lead.speed, b, horizon)
    ramp = max(d - prev, 0.0) / (2.0 * cfg.brake_jerk) if cfg.brake_jerk > 0.0 else 0.0
    t1, (s1, v1) = t0 + ramp, _truck_at(t0 + ramp, t0, s0, u0, prev)
    t_stop_l = min(horizon, lead.speed / b) if b > 0.0 else 0.0
    t_stop = t1 + (v1 / d if d > 0.0 else math.inf)

    def truck(t: float) -> tuple[float, float]:
        return _truck_at(t, t0, s0, u0, prev) if t < t1 else _truck_at(t, t1, s1, v1, d)

    def gap_at(t: float) -> float:
        return gap + leader(t)[0] - truck(t)[0]

    def closing(t: float) -> float:
        return truck(t)[1] - leader(t)[1]

    cuts = sorted({t0, t1, *([t_stop_l] if t_stop_l > t0 else []), *([t_stop] if math.isfinite(t_stop) else [])})
    best = gap_at(cuts[0])
    for t in cuts[1:]:
        best = min(best, gap_at(t))
        if best < floor:
            return best
    for lo, hi in zip(cuts, cuts[1:]):  # the gap's minimum inside a piece: closing speed + -> -
        c_lo, c_hi = closing(lo + 1e-9), closing(hi - 1e-9)
        if c_lo > 0.0 >= c_hi:
            best = min(best, gap_at(lo + (hi - lo) * c_lo / (c_lo - c_hi)))
            if best < floor:
                return best
    if closing(cuts[-1] + 1.0) > 1e-9:  # still closing in after the last piece: forever
        return -math.inf
    return best


def min_gap(gap: float, v: float, lead: Neighbour, d: float, cfg: PolicyConfig, in_flight: Sequence[float] = (),
            dt: float = 0.05, prev: float = 0.0) -> float:
    """Smallest bumper gap [m] to ``lead`` if the truck brakes at ``d`` [m/s^2] once the lag is over.

    The truck at ``v`` [m/s] first drives the decelerations in flight (``in_flight``, one per
    ``dt``, over ``cfg.brake_lag_s``), then holds ``prev`` (the last command) for the equivalent
    delay of the jerk-limited rise to ``d``, then brakes at ``d`` to a stop. The leader keeps its
    predicted braking (:func:`leader_braking`) for ``cfg.leader_brake_horizon_s``, then its speed,
    and never reverses. Gap and speeds are piecewise linear/quadratic in time, so the minimum is
    at a piece boundary or where the closing speed crosses zero; all are evaluated (during the
    dead time at the ends of the slices in flight). ``-inf`` if the truck never stops closing in
    (``d = 0`` behind a slower leader).
    """
    t0, s0, u0 = _lag_phase(v, in_flight, cfg.brake_lag_s, dt)
    return min(_lag_min_gap(gap, v, lead, cfg, in_flight, dt, t0), _min_gap_after(gap, lead, d, cfg, t0, s0, u0, prev))


def needed_decel(v: float, lead: Neighbour, cfg: PolicyConfig, in_flight: Sequence[float] = (), dt: float = 0.05,
                 prev: float = 0.0, compared_with: Sequence[float] = ()) -> float:
    """Deceleration [m/s^2] the truck needs, after the lag, to stay behind ``lead`` with the keep margin.

    The margin is ``standstill_gap_m + keep.headway_s * u`` with ``u`` the leader's predicted
    final speed (2.5 m behind a stopped vehicle). 0 if none is needed; inf if no deceleration up
    to ``max(emergency_decel, sqrt(v brake_jerk))`` (at most 30 m/s^2) after the lag would do.
    A vehicle inside the margin (it cut in close), or so close that no braking after the lag
    keeps the margin, is given room with service braking while the time to collision stays at
    or above ``keep.ttc_s + brake_lag_s``, and needs an infinite deceleration below it (as hard
    as the road allows; the first version's rule, without the lag, in
    :func:`~stplan.traffic.rules.manoeuvre_braking`).

    Parameters
    ----------
    v : float
        Truck speed [m/s].
    lead : Neighbour
        The leader; not present: 0.
    cfg : PolicyConfig
    in_flight : sequence of float
        Decelerations already commanded and acting over the next ``brake_lag_s`` [m/s^2],
        oldest first, one per ``dt``; empty: the truck coasts during the lag.
    dt : float
        Step of ``in_flight`` [s].
    prev : float
        The last command [m/s^2] (the jerk-limited rise starts from it).
    compared_with : sequence of float
        Thresholds [m/s^2] the caller only compares the need with (``>`` or ``>=``), for a
        caller that needs no more than that: the search stops once its bracket lies on one
        side of each, and the value returned is its upper end, not the need itself, but on
        the same side of each threshold as the need (below: under it; above: over it).
        Empty (default): the need, to the full resolution. Most of the policy's steps ask
        only whether the need passes a threshold (3 of the 14 steps of the search, measured).
    """
    if not lead.present or not math.isfinite(lead.gap):
        return 0.0
    b = leader_braking(lead)
    _, u_end = travel(lead.speed, -b, cfg.leader_brake_horizon_s, cfg.leader_brake_horizon_s)
    if v <= u_end and v <= lead.speed:
        return 0.0
    g0 = cfg.standstill_gap_m + cfg.keep.headway_s * u_end
    if lead.gap < g0:
        return _close_in(v, lead, cfg)
    if _clearly_mild(v, u_end, lead.gap, g0, cfg):
        return 0.0
    t0, s0, u0 = _lag_phase(v, in_flight, cfg.brake_lag_s, dt)
    if _lag_min_gap(lead.gap, v, lead, cfg, in_flight, dt, t0) < g0:
        return _close_in(v, lead, cfg)  # the braking in flight already takes the truck inside the margin

    def keeps(d: float) -> bool:
        return _min_gap_after(lead.gap, lead, d, cfg, t0, s0, u0, prev, floor=g0) >= g0

    if keeps(0.0):
        return 0.0
    # the jerk-limited rise delays a harder braking more: beyond d = sqrt(v jerk) harder braking stops
    # later, so the search ends there (never below the largest deceleration the policy commands)
    d_hi = min(_D_MAX, max(cfg.emergency_decel, math.sqrt(v * cfg.brake_jerk))) if cfg.brake_jerk > 0.0 else _D_MAX
    if not keeps(d_hi):
        return _close_in(v, lead, cfg)
    lo, hi = 0.0, d_hi
    for _ in range(_BISECT):
        # (hi only falls, and the final hi lies above lo: below x now is below it at the end, at or above x too)
        if compared_with and all(hi < x or lo >= x for x in compared_with):
            break
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if keeps(mid) else (mid, hi)
    return hi


def _clearly_mild(v: float, u_end: float, gap: float, g0: float, cfg: PolicyConfig) -> bool:
    """Whether braking at ``_MILD`` keeps the margin by a closed-form bound: the need is then below every
    threshold the policy compares it with (``release_need``, ``brake_onset``), and 0 is returned for it.

    The bound: the truck coasts through the lag and the jerk-limited rise (the commands in flight only
    shorten its travel), then brakes at ``_MILD`` down to the leader's predicted final speed ``u_end``,
    which the leader never drives below; the gap then shrinks by at most ``(v - u_end) (lag + ramp) +
    (v - u_end)^2 / (2 _MILD)``. Most steps of flowing traffic end here: the exact search costs
    0.35-0.5 ms a call (measured), the bound about 1 us. The reported need stays monotone (falling
    with the gap, rising with the speed), as 0 lies below every exact value past the bound.
    """
    rel = v - u_end
    if rel <= 0.0:
        return True
    mild = min(_MILD, 0.8 * cfg.release_need, 0.8 * cfg.brake_onset)  # (below the thresholds as configured)
    if mild <= 0.0:
        return False
    ramp = mild / (2.0 * cfg.brake_jerk) if cfg.brake_jerk > 0.0 else 0.0
    return gap - rel * (cfg.brake_lag_s + ramp) - rel * rel / (2.0 * mild) >= g0


def _close_in(v: float, lead: Neighbour, cfg: PolicyConfig) -> float:
    """A vehicle inside the keep margin, or so close that no braking after the lag keeps it.

    Service braking opens the gap while the time to collision stays at or above the keep
    threshold plus the lag (a vehicle that cut in close at almost the truck's speed); below it,
    or alongside, the need is infinite (as hard as the road allows).
    """
    if lead.gap > 0.0 and time_to_collision(lead.gap, v - lead.speed) >= cfg.keep.ttc_s + cfg.brake_lag_s:
        return cfg.service_decel
    return math.inf


def stopping_distance(v: float, d: float, cfg: PolicyConfig) -> float:
    """Distance [m] the truck at ``v`` needs to stop braking at ``d`` after the lag, from rest of the brakes."""
    ramp = d / (2.0 * cfg.brake_jerk) if cfg.brake_jerk > 0.0 else 0.0
    return v * (cfg.brake_lag_s + ramp) + (v * v / (2.0 * d) if d > 0.0 else math.inf)


# the brake demand of full braking [m/s^2]: the roll model's largest (stplan.vehicle.simulate.TruckModel.advance);
# its ABS turns it into what the tyres give, the capacity
FULL_BRAKE_DEMAND = 15.0


def measured_braking(accel: float) -> float:
    """The deceleration [m/s^2] >= 0 of a measured acceleration (0 when it is not slowing or unknown).

    The whole measured deceleration counts as braking (rolling and air resistance give about
    0.1-0.2 m/s^2 of it at highway speed): a take-over errs towards brakes already applied.
    """
    return max(-accel, 0.0) if math.isfinite(accel) else 0.0


def brake_demand(cmd: float, capacity: float) -> float:
    """The brake demand [m/s^2] that gives the policy's command ``cmd``: full braking at the capacity.

    The capacity (:func:`stplan.vehicle.braking.max_decel`) is what full braking with ABS
    achieves; a demand of exactly the capacity achieves less (2.92 of 3.01 m/s^2 at mu 0.35,
    40 t: the axles reach their friction one after another). So a command at the capacity asks
    for full braking; below it the demand is the command.
    """
    return FULL_BRAKE_DEMAND if cmd >= capacity * (1.0 - 1e-9) else cmd


def smooth_decel(target: float, prev: float, dt: float, cfg: PolicyConfig, cap: float) -> float:
    """The command [m/s^2]: ``target`` reached at ``brake_jerk`` up, ``brake_release_jerk`` down, within [0, cap]."""
    up, down = cfg.brake_jerk * dt, cfg.brake_release_jerk * dt
    cmd = min(target, prev + up) if target >= prev else max(target, prev - down)
    return min(max(cmd, 0.0), cap)
