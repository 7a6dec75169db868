"""Emergencies of the policy: braking to the road's capacity with the air-brake lag, evasion, no over-reaction.

No traffic simulator: the policy's commands are integrated in a small kinematic loop here,
with the brakes acting ``brake_lag_s`` after the command (a dead time) and never beyond the
road's friction; the evasion service is a fake that offers a quintic path into the asked lane.
"""
from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stplan.baselines import quintic_path
from stplan.decision import decide
from stplan.path import bspline_path
from stplan.traffic import (CHANGING, DONE, EVADING, NONE, AbortResult, AccelTrend, LaneGeometry, Neighbour, Observation, PathOption,
                            PlanResult, PolicyConfig, PolicyContext, PolicyState, StepInput, TruckNow, needed_decel,
                            smooth_decel, step)
from stplan.traffic.braking import FULL_BRAKE_DEMAND, brake_demand

V = 100 / 3.6
G = 9.81
DT = 0.05
# a 3-lane road, the truck in the middle lane (1), the scenario's target lane on its left (2)
GEOM = LaneGeometry(y_origin=-5.625, y_target=-1.875, lane_width=3.75, ego_width=2.6, ego_length=22.3,
                    front_to_rear_axle=7.0)
LANES = (0, 1, 2)
CFG = PolicyConfig()


def no_plan(speed: float, road_curvature=(0.0,)) -> PlanResult:
    return PlanResult(speed, speed + 10.0, (), reason="no candidate inside the roll-stability boundary")


def evade_into(asked: list | None = None, duration_s: float = 2.5):
    """A fake evasion service: one quintic path from the truck's rear axle into the lane asked for."""
    def evade(truck: TruckNow, lane: int, decel: float) -> PlanResult:
        if asked is not None:
            asked.append((lane, decel))
        dy = CTX_Y[lane] - truck.y_rear
        path = quintic_path(speed=max(truck.speed, 5.0), lateral_offset=dy, duration_s=duration_s)
        tried = [{"duration_s": duration_s, "lane": lane, "feasible": True}]  # the roll model's verdicts (fake)
        return PlanResult(truck.speed, 0.0, (PathOption.of(0, path.translated(truck.x_rear, truck.y_rear), 1.0),),
                          info={"evasion_candidates": tried})
    return evade


CTX_Y = {0: -9.375, 1: -5.625, 2: -1.875}


def context(max_decel=math.nan, evade=None, plan=no_plan, **cfg) -> PolicyContext:
    return PolicyContext(PolicyConfig(**cfg), GEOM, 0.6, V, DT, decide, plan, lambda *a: AbortResult(None),
                         origin=1, target=2, max_decel=max_decel, evade=evade)


def obs(t, x_front, speed, accel=0.0, lead=NONE, left=(NONE, NONE), right=(NONE, NONE)) -> Observation:
    return Observation(time=t, x=x_front, y=GEOM.y_origin, speed=speed, accel=accel, lane=1,
                       leaders=(right[0], lead, left[0]), followers=(right[1], NONE, left[1]), n_vehicles=1,
                       lanes=LANES)


def car(gap, speed=0.0, vid="car", accel=0.0, accel_now=math.nan):
    return Neighbour(vid, gap, speed, accel, 1.8, 4.5, accel_now=accel_now)


def drive(ctx: PolicyContext, gap0: float, capacity: float, v0: float = V, t_max: float = 30.0, lead_speed=0.0):
    """Integrate the policy's commands behind a vehicle ``gap0`` ahead (stopped by default).

    Returns (min gap, commands, events, final state, steps). The brakes act ``brake_lag_s`` after
    the command and give at most ``capacity``; a ``cruise`` action (the simulator) brakes nothing,
    the worst case, so the test shows the policy does not leave a conflict to the simulator.
    """
    k = int(round(ctx.cfg.brake_lag_s / DT))
    queue = [0.0] * k
    x, v, x_car, a_real = 300.0, v0, 300.0 + gap0, 0.0
    state, cmds, events, gaps = PolicyState(), [], [], []
    t = 0.0
    while t < t_max and v > 0.0:
        gap = x_car - x
        gaps.append(gap)
        if gap <= 0.0:
            break
        o = obs(t, x, v, -a_real, lead=car(gap, lead_speed))
        res = step(state, StepInput(t, o, TruckNow(x - 7.0, GEOM.y_origin, x, v)), ctx)
        state = res.state
        events += [(t, k_, d) for k_, d in res.events]
        if res.action.start is not None:
            break
        cmd = res.action.braking.decel if res.action.longitudinal != "cruise" else 0.0
        cmds.append((res.action.longitudinal, cmd, res.action.braking.emergency))
        queue.append(cmd)
        a_real = min(queue.pop(0), capacity)
        dv = min(a_real * DT, v)
        x += (v - 0.5 * dv) * DT
        v -= dv
        x_car += lead_speed * DT
        t += DT
    return min(gaps + [x_car - x]), cmds, events, state, t


GAPS = (90.0, 120.0, 150.0, 190.0)
MUS = (0.3, 0.45, 0.6, 0.75, 0.9)


def _stops_in_time(gap: float, mu: float, v: float = V) -> bool:
    """The brief's criterion: braking at 0.8 mu g after half a second stops the truck within the gap."""
    return v * v / (2.0 * 0.8 * mu * G) + 0.5 * v < gap


@pytest.mark.parametrize("gap", GAPS)
@pytest.mark.parametrize("mu", MUS)
def test_a_stopped_car_is_stopped_for_or_evaded(gap, mu):
    cap = 0.8 * mu * G
    ctx = context(max_decel=cap, evade=evade_into())
    g_min, cmds, events, state, _ = drive(ctx, gap, cap)
    assert all(0.0 <= c <= cap + 1e-12 for _, c, _ in cmds)  # never more than the capacity
    kinds = [k for _, k, _ in events]
    # no planned path clears the car at any speed (the plan service offers none) and the lane beside it
    # is free: the truck goes round it on an evasive path rather than stopping in a live lane, also where
    # it could stop (without an evasion it brakes: test_service_braking_where_it_suffices and below)
    assert "evasion_start" in kinds and state.mode == EVADING and g_min > 0.0
    start = next(d for _, k, d in events if k == "evasion_start")
    assert start["lane"] == 2 and start["gap_obstacle"] >= start["gap_needed"]  # the target lane, clear of the car
    assert start["decel"] <= CFG.evade_decel_share * cap + 1e-12 and start["capacity"] == pytest.approx(cap)


@pytest.mark.parametrize("gap,mu", [(g, m) for g in GAPS for m in MUS if _stops_in_time(g, m)])
def test_without_a_way_round_the_truck_stops_wherever_the_brief_says_it_can(gap, mu):
    """No evasion offered: the truck stops short of the car wherever 0.8 mu g after 0.5 s stops it."""
    cap = 0.8 * mu * G
    g_min, cmds, _, _, _ = drive(context(max_decel=cap), gap, cap)
    assert g_min > 0.0 and all(c <= cap + 1e-12 for _, c, _ in cmds)


@pytest.mark.parametrize("gap,mu", [(90.0, 0.3), (120.0, 0.45)])
def test_without_an_evasion_the_truck_brakes_at_the_capacity_only(gap, mu):
    cap = 0.8 * mu * G
    g_min, cmds, events, state, _ = drive(context(max_decel=cap), gap, cap)
    assert max(c for _, c, _ in cmds) == pytest.approx(cap) and all(c <= cap + 1e-12 for _, c, _ in cmds)
    emerg = [d for _, k, d in events if k == "emergency_braking"]
    assert len(emerg) == 1 and emerg[0]["needed"] > cap and emerg[0]["capacity"] == pytest.approx(cap)
    assert {"cause", "needed", "commanded", "capacity"} <= set(emerg[0])


def test_an_evasion_the_caller_did_not_offer_is_never_started():
    cap = 0.8 * 0.3 * G
    ctx = context(max_decel=cap, evade=lambda truck, lane, decel: None)
    _, cmds, events, state, _ = drive(ctx, 90.0, cap)
    assert "evasion_start" not in [k for _, k, _ in events] and state.mode != EVADING


def test_service_braking_where_it_suffices():
    # 190 m: service braking after the lag stops the truck (27.8^2 / 6 + 11 + 2.5 = 142 m)
    cap = 0.8 * 0.9 * G
    g_min, cmds, events, _, _ = drive(context(max_decel=cap), 190.0, cap)
    assert g_min > 0.0 and max(c for _, c, _ in cmds) <= CFG.service_decel + 1e-9
    assert not any(e for *_, e in cmds) and "emergency_braking" not in [k for _, k, _ in events]
    # the braking starts at once (the car is seen at 190 m, within the sensing range) at service level
    assert cmds[0][0] == "brake" and 0.0 < cmds[0][1] <= CFG.service_decel
    # ... and no harder than the stop needs (no lower-speed change is possible: nothing to slow for)
    assert max(c for _, c, _ in cmds) <= needed_decel(V, car(190.0), CFG) + 0.05


def test_a_stopped_car_at_the_sensing_range_needs_no_more_than_service_braking():
    assert needed_decel(V, car(200.0), CFG) <= CFG.service_decel
    assert needed_decel(V, car(120.0), CFG) > CFG.service_decel


def test_the_command_is_jerk_limited():
    cap = 0.8 * 0.75 * G
    _, cmds, _, _, _ = drive(context(max_decel=cap), 90.0, cap)
    c = [x for _, x, _ in cmds]
    rises = [b - a for a, b in zip(c, c[1:])]
    assert max(rises) <= CFG.brake_jerk * DT + 1e-9 and min(rises) >= -CFG.brake_release_jerk * DT - 1e-9
    assert smooth_decel(8.0, 0.0, DT, CFG, 5.0) == pytest.approx(0.5)
    assert smooth_decel(0.0, 3.0, DT, CFG, 5.0) == pytest.approx(3.0 - 1.25)  # releases faster
    assert smooth_decel(9.0, 4.9, DT, CFG, 5.0) == 5.0  # never beyond the capacity


def _brake_and_release(measured: bool) -> list[tuple[int, bool, float, float]]:
    """(step, emergency, needed, commanded): a leader 20 m ahead at 25 m/s brakes at 4.5 m/s^2 for 1 s, then drives on."""
    ctx = context()
    v, gap, vl = 25.0, 20.0, 25.0
    trend = AccelTrend(DT, CFG.accel_trend_s, CFG.accel_hard_brake)
    state, t, flags = PolicyState(), 0.0, []
    for i in range(80):
        a_l = -4.5 if i < 20 else 0.0
        a_tr = trend.update({"l": a_l})["l"]  # the bridge's trend: releases with a 1 s time constant
        lead = car(gap, vl, "l", accel=a_tr, accel_now=a_l if measured else math.nan)
        res = step(state, StepInput(t, obs(t, 300.0, v, lead=lead), TruckNow(293.0, GEOM.y_origin, 300.0, v)), ctx)
        state = res.state
        d = res.action.braking.decel if res.action.longitudinal != "cruise" else 0.0
        flags.append((i, res.action.braking.emergency, res.action.braking.needed, d))
        v = max(v - d * DT, 0.0)
        vl = max(vl + a_l * DT, 0.0)
        gap += (vl - v) * DT
        t += DT
    return flags


def test_a_leader_that_stopped_braking_does_not_keep_the_truck_in_emergency():
    """Issue 24 (b): the trend still read -4.5 m/s^2 when the leader had stopped braking."""
    flags = _brake_and_release(measured=True)
    assert any(e for i, e, _, _ in flags if i < 20)  # while it brakes hard, it is an emergency
    after = [f for f in flags if f[0] >= 20]
    assert not any(e for _, e, _, _ in after)
    # once the leader has released, no more than service braking is needed to stay behind it
    assert max(n for _, _, n, _ in after) <= CFG.service_decel
    # with the trend alone (no measured acceleration from the bridge) the emergency outlasts the release
    assert any(e for i, e, _, _ in _brake_and_release(measured=False) if i >= 20)


def test_the_trend_alone_would_have_been_an_emergency():
    # the same leader with its trend at -4.5 m/s^2 and no measured release
    lead = car(18.0, 21.0, "l", accel=-4.5)
    released = replace(lead, accel_now=0.0)
    assert needed_decel(25.0, lead, CFG) > needed_decel(25.0, released, CFG)
    assert needed_decel(25.0, released, CFG) <= CFG.service_decel


def test_flowing_traffic_needs_no_policy_braking():
    # a leader at the following gap, at the truck's speed or faster: SUMO drives, no braking
    ctx = context()
    for lead in (car(30.0, V), car(45.0, 25.0 + 0.0 * V, accel=0.5), car(80.0, 24.0, accel=-1.0, accel_now=-1.3)):
        res = step(PolicyState(), StepInput(0.0, obs(0.0, 300.0, 25.0, lead=lead), TruckNow(293.0, GEOM.y_origin, 300.0, 25.0)),
                   ctx)
        assert res.action.longitudinal in ("cruise", "hold") and res.action.braking.decel == 0.0


def test_evasion_prefers_the_target_lane_then_the_other_adjacent_one():
    cap = 0.8 * 0.3 * G
    asked: list = []
    blocked = (Neighbour("b", -3.0, V, 0.0, 1.8, 4.5), NONE)  # alongside in the left (target) lane
    ctx = context(max_decel=cap, evade=evade_into(asked))
    t = TruckNow(293.0, GEOM.y_origin, 300.0, V)
    res = step(PolicyState(), StepInput(0.0, obs(0.0, 300.0, V, lead=car(80.0), left=blocked), t), ctx)
    assert res.state.mode == EVADING and res.state.man.lane == 0 and res.state.man.kind == "evasion"
    assert res.state.man.y_goal == pytest.approx(CTX_Y[0]) and res.action.start is res.state.man
    assert res.action.braking.emergency and 0.0 < res.action.braking.decel <= cap
    free = step(PolicyState(), StepInput(0.0, obs(0.0, 300.0, V, lead=car(80.0)), t), context(max_decel=cap, evade=evade_into()))
    assert free.state.man.lane == 2
    # both adjacent lanes blocked: brake only
    both = step(PolicyState(), StepInput(0.0, obs(0.0, 300.0, V, lead=car(80.0), left=blocked, right=blocked), t), ctx)
    assert both.state.mode != EVADING and both.action.longitudinal == "brake"
    # a lane that was not observed is not evaded into
    unseen = replace(obs(0.0, 300.0, V, lead=car(80.0)), lanes=(1,))
    assert step(PolicyState(), StepInput(0.0, unseen, t), ctx).state.mode != EVADING


def test_an_evasion_path_that_does_not_clear_the_obstacle_is_not_started():
    cap = 0.8 * 0.3 * G
    ctx = context(max_decel=cap, evade=evade_into(duration_s=6.0))  # 170 m long: too slow sideways for 60 m
    res = step(PolicyState(), StepInput(0.0, obs(0.0, 300.0, V, lead=car(60.0)), TruckNow(293.0, GEOM.y_origin, 300.0, V)), ctx)
    assert res.state.mode != EVADING and res.action.longitudinal == "brake" and res.action.braking.emergency


def test_an_evasion_brakes_on_and_ends_in_its_lane():
    cap = 0.8 * 0.3 * G
    ctx = context(max_decel=cap, evade=evade_into())
    t0 = TruckNow(293.0, GEOM.y_origin, 300.0, V)
    res = step(PolicyState(), StepInput(0.0, obs(0.0, 300.0, V, lead=car(80.0)), t0), ctx)
    s, man = res.state, res.state.man
    ev = dict(res.events)["evasion_start"]
    assert {"lane", "path", "speed", "decel", "lane_gaps", "gap_obstacle"} <= set(ev)
    # the candidates the evasion service tried come back in its answer and go out in the event
    assert ev["evasion_candidates"] == [{"duration_s": 2.5, "lane": ev["lane"], "feasible": True}]
    mid = step(s, StepInput(0.5, obs(0.5, 314.0, V - 1.0, lead=car(66.0)),
                            TruckNow(307.0, GEOM.y_origin + 0.3, 314.0, V - 1.0, False)), ctx)
    assert mid.state.mode == EVADING and mid.action.longitudinal == "manoeuvre"
    assert mid.action.braking.decel == pytest.approx(min(man.decel, s.brake_cmd + CFG.brake_jerk * DT))
    end = step(mid.state, StepInput(3.0, obs(3.0, man.x_end + 8.0, 20.0, lead=NONE),
                                    TruckNow(man.x_end + 1.0, CTX_Y[2], man.x_end + 8.0, 20.0, False)), ctx)
    assert end.state.mode == DONE and dict(end.events)["evasion_end"]["lane"] == 2


def _plan_by_speed(speed: float, road_curvature=(0.0,)) -> PlanResult:
    """Nothing inside the roll boundary above 20 m/s; below, a short path with a short run-in (synthetic)."""
    if speed > 20.0:
        return PlanResult(speed, speed + 10.0, (), reason="no candidate inside the roll-stability boundary", slow_to=20.0)
    return PlanResult(speed, 0.5 * speed + 5.0, (PathOption.of(0, bspline_path(10.0, 15.0, 3.75), 1.0),))


def _plan_at(speed: float, road_curvature=(0.0,)) -> PlanResult:
    return PlanResult(speed, speed * 1.0 + 10.0, (PathOption.of(22, bspline_path(30.0, 60.0, 3.75), 1.0),))


def test_a_stopped_leader_no_path_clears_at_speed_brakes_at_service_and_changes_slower():
    cap = 0.8 * 0.6 * G
    ctx = context(max_decel=cap, plan=_plan_by_speed)
    g_min, cmds, events, state, t = drive(ctx, 190.0, cap)
    kinds = [k for _, k, _ in events]
    red = next(d for _, k, d in events if k == "speed_reduction" and "stopped or slow" in d["reason"])
    assert red["to"] <= 20.0
    assert state.mode == CHANGING and "lane_change_start" in kinds and g_min > 0.0
    start = next(d for _, k, d in events if k == "lane_change_start")
    assert start["speed"] <= 20.0 and start["gap_leader"] >= start["start_gap_needed"]
    # service braking (the change resolves the conflict), jerk-limited up to it, no emergency
    assert max(c for _, c, _ in cmds) == pytest.approx(CFG.service_decel) and not any(e for *_, e in cmds)
    assert "emergency_braking" not in kinds


def test_a_stopped_leader_is_passed_at_speed_without_the_moving_leader_margin():
    # 150 m: the 120 m path needs 172.6 m behind a leader that may brake (2.5 s of closing), 131 m
    # behind a stopped car (1 s); the truck changes at once at 100 km/h into the free lane
    res = step(PolicyState(), StepInput(0.0, obs(0.0, 300.0, V, lead=car(150.0)), TruckNow(293.0, GEOM.y_origin, 300.0, V)),
               context(plan=_plan_at))
    assert res.state.mode == CHANGING
    start = dict(res.events)["lane_change_start"]
    assert start["speed"] == pytest.approx(V) and 120.0 < start["start_gap_needed"] < 150.0


@settings(max_examples=60, deadline=None)
@given(gap=st.floats(3.0, 300.0), v=st.floats(0.5, 40.0), vl=st.floats(0.0, 40.0), al=st.floats(-8.0, 2.0),
       more=st.floats(0.1, 50.0))
def test_needed_deceleration_falls_with_the_gap_and_rises_with_the_speed(gap, v, vl, al, more):
    lead = car(gap, vl, accel=al)
    d = needed_decel(v, lead, CFG)
    assert d >= 0.0
    if d == CFG.service_decel or not math.isfinite(d):
        return  # a vehicle that cut in close: a fixed rule (service braking or all the road gives)
    assert d >= 0.0
    assert needed_decel(v, replace(lead, gap=gap + more), CFG) <= d + 1e-6
    faster = needed_decel(v + 1.0, lead, CFG)
    assert faster >= d - 1e-6 or faster == CFG.service_decel  # (or the cut-in rule)
    # braking already in flight never raises the need
    assert needed_decel(v, lead, CFG, in_flight=(2.0,) * 8, prev=2.0) <= d + 1e-6


@settings(max_examples=40, deadline=None)
@given(gap=st.floats(1.0, 250.0), v=st.floats(1.0, 38.0), vl=st.floats(0.0, 38.0), mu=st.floats(0.1, 1.0),
       prev=st.floats(0.0, 8.0))
def test_the_command_stays_within_zero_and_the_capacity(gap, v, vl, mu, prev):
    cap = 0.8 * mu * G
    ctx = context(max_decel=cap, evade=evade_into())
    state = PolicyState(brake_cmd=min(prev, cap), brake_hist=(min(prev, cap),) * 8, braking=prev > 0.0)
    res = step(state, StepInput(0.0, obs(0.0, 300.0, v, lead=car(gap, vl)), TruckNow(293.0, GEOM.y_origin, 300.0, v)), ctx)
    assert 0.0 <= res.action.braking.decel <= cap + 1e-12
    assert res.action.speed >= 0.0


def test_the_brakes_are_released_at_the_release_rate_then_handed_back_to_sumo():
    ctx = context()
    state = PolicyState(mode="follow", brake_cmd=3.0, brake_hist=(3.0,) * 8, braking=True, emergency=True)
    seen = []
    for i in range(5):  # the obstacle is gone (it turned off): nothing ahead
        o = obs(0.05 * i, 300.0, 20.0, accel=-3.0)
        res = step(state, StepInput(o.time, o, TruckNow(293.0, GEOM.y_origin, 300.0, 20.0)), ctx)
        state = res.state
        seen.append((res.action.longitudinal, res.action.braking.decel))
    assert seen[:3] == [("brake", pytest.approx(1.75)), ("brake", pytest.approx(0.5)), ("cruise", 0.0)]
    assert not state.braking and not state.emergency and seen[3][0] == "cruise"


def test_an_emergency_is_logged_once_per_episode_with_its_numbers():
    cap = 0.8 * 0.75 * G
    _, cmds, events, _, _ = drive(context(max_decel=cap), 90.0, cap)
    emerg = [d for _, k, d in events if k == "emergency_braking"]
    assert len(emerg) == 1
    e = emerg[0]
    assert e["needed"] > CFG.service_decel and e["capacity"] == pytest.approx(cap) and e["commanded"] <= cap
    assert "car" in e["cause"] and e["by"] == "policy"


def test_on_a_road_that_gives_less_than_service_braking_the_capacity_is_the_limit():
    """Issue 24 (c): 5.23 m/s^2 commanded on mu 0.2."""
    cap = 0.8 * 0.2 * G  # 1.57 m/s^2
    g_min, cmds, events, _, _ = drive(context(max_decel=cap), 190.0, cap)
    assert max(c for _, c, _ in cmds) == pytest.approx(cap) and all(c <= cap + 1e-12 for _, c, _ in cmds)
    assert "emergency_braking" in [k for _, k, _ in events]  # more than the road gives: an emergency, not service
    # during a manoeuvre too
    from stplan.traffic import manoeuvre_braking
    br = manoeuvre_braking(25.0, [car(40.0, 15.0)], CFG, max_decel=cap)
    assert br.decel == pytest.approx(cap) and br.emergency and br.needed > cap


def test_a_target_lane_leader_that_released_its_brake_mid_change_is_no_emergency():
    """Issue 24 (b): 36 emergency brakes during changes where 0.4 m/s^2 was needed."""
    ctx = context(plan=_plan_at)
    truck_lead = Neighbour("lead", 90.0, 70 / 3.6, 0.0, 2.55, 16.5)
    s = step(PolicyState(), StepInput(0.0, obs(0.0, 300.0, V, lead=truck_lead), TruckNow(293.0, GEOM.y_origin, 300.0, V)),
             ctx).state
    assert s.mode == CHANGING
    x_front = s.man.profile.x_at_offset(0.8)
    x_rear = x_front - 7.0
    truck = TruckNow(x_rear, GEOM.y_origin + s.man.profile.offset_at(x_rear), x_front, V, False)

    def braking(accel_now):
        tl = car(18.0, 25.0, "tl", accel=-4.5, accel_now=accel_now)  # its trend still reads -4.5 m/s^2
        o = obs(2.0, x_front, V, lead=replace(truck_lead, gap=60.0), left=(tl, NONE))
        return step(s, StepInput(2.0, o, truck), ctx).action.braking

    released, braking_now = braking(0.0), braking(-4.5)
    assert not released.emergency and released.needed < 1.0
    assert braking_now.emergency  # while it does brake that hard, it is one


def test_emergency_settings_are_checked_and_emergency_thresholds_are_looser_than_keep():
    from stplan.traffic import EMERGENCY, KEEP
    for bad in ({"brake_jerk": 0.0}, {"brake_release_jerk": 0.0}, {"brake_lag_s": -0.1}):
        with pytest.raises(ValueError):
            PolicyConfig(**bad)
    assert EMERGENCY.ttc_s < KEEP.ttc_s and EMERGENCY.headway_s < KEEP.headway_s
    assert EMERGENCY.follower_decel > KEEP.follower_decel and EMERGENCY.standstill_gap_m < KEEP.standstill_gap_m
    assert EMERGENCY.follower_headway_s < KEEP.follower_headway_s
    assert PolicyConfig().to_json()["emergency"]["ttc_s"] == EMERGENCY.ttc_s  # recorded with the run


def test_an_impact_braking_cannot_avoid_gets_full_braking_at_once():
    """A car standing 47 m ahead at 100 km/h (a stop takes about 63 m): no comfort ramp, the capacity from
    the first step, which lowers the impact speed against the jerk-limited rise."""
    cap = 0.8 * 0.9 * G
    g_min, cmds, _, _, _ = drive(context(max_decel=cap), 47.0, cap)
    assert cmds[0][1] == pytest.approx(cap) and cmds[0][2]  # an emergency, at the capacity at once
    ramped = context(max_decel=cap, full_brake_ttc_s=0.0)  # the ramp only
    _, cmds_ramped, _, _, _ = drive(ramped, 47.0, cap)
    assert cmds_ramped[0][1] < cap / 2.0 and g_min <= 0.0  # the impact is not avoided either way ...
    # ... but the truck arrives slower: more of its speed is gone over the first second
    assert sum(c for _, c, _ in cmds[:20]) > sum(c for _, c, _ in cmds_ramped[:20]) + 2.0


@given(gap=st.floats(20.0, 400.0), v=st.floats(10.0, 35.0), vl=st.floats(0.0, 35.0))
@settings(max_examples=200, deadline=None)
def test_the_fast_bound_only_hides_needs_below_every_threshold(gap, v, vl):
    """Where the closed-form bound reports 0, the exact search finds a need below release_need."""
    from stplan.traffic import braking

    lead = car(gap, vl)
    if needed_decel(v, lead, CFG) == 0.0:
        old = braking._MILD
        try:
            braking._MILD = 0.0  # the bound off: the exact search everywhere
            exact = needed_decel(v, lead, CFG)
        finally:
            braking._MILD = old
        assert exact < min(CFG.release_need, CFG.brake_onset)


@settings(max_examples=200, deadline=None)
@given(gap=st.floats(3.0, 200.0), v=st.floats(5.0, 35.0), v_lead=st.floats(0.0, 30.0), accel=st.floats(-6.0, 1.0))
def test_needed_decel_compared_with_gives_the_side_of_each_threshold(gap, v, v_lead, accel):
    """A search stopped early (compared_with) is on the need's side of every threshold it was given, for > and >=."""
    lead = Neighbour("l", gap, v_lead, accel, 1.8, 4.5)
    need = needed_decel(v, lead, CFG)
    thresholds = (CFG.service_decel, CFG.brake_onset, CFG.release_need)
    rough = needed_decel(v, lead, CFG, compared_with=thresholds)
    assert [rough > x for x in thresholds] == [need > x for x in thresholds]
    assert [rough >= x for x in thresholds] == [need >= x for x in thresholds]


def test_a_command_at_the_capacity_asks_for_full_braking():
    """The capacity is what full braking with ABS gives; a demand of exactly it gives less."""
    cap = 3.006
    assert brake_demand(cap, cap) == FULL_BRAKE_DEMAND
    assert brake_demand(2.5, cap) == 2.5 and brake_demand(0.0, cap) == 0.0
