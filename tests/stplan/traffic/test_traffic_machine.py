"""Transitions of the lane-change state machine on hand-made observations (no traffic simulator).

The planner service is a real cluster path at a fixed cost (the boundary's work is tested
elsewhere); the decision is the real fuzzy decision; the abort service returns a real
quintic path or None with the candidates it tried, as the roll-checked one of stplan.services does.
"""
from __future__ import annotations

from dataclasses import replace

import pytest

from stplan.baselines import quintic_path
from stplan.decision import decide
from stplan.path import bspline_path
from stplan.traffic import (ABORTING, APPROACH, CHANGING, CRUISE, DONE, FOLLOW, NONE, AbortResult, LaneGeometry, Neighbour,
                            Observation, PathOption, PlanResult, PolicyConfig, PolicyContext, PolicyState, StepInput,
                            TruckNow, step)

V = 100 / 3.6
GEOM = LaneGeometry(y_origin=-9.375, y_target=-5.625, lane_width=3.75, ego_width=2.6, ego_length=22.3,
                    front_to_rear_axle=7.0)
PATH = bspline_path(30.0, 60.0, 3.75)  # the shipped cluster's longest path, 120 m


def plan_at(speed: float, road_curvature=(0.0,)) -> PlanResult:
    return PlanResult(speed, speed * 1.0 + 10.0, (PathOption.of(22, PATH, 1.0),), info={"boundary": "test"})


def no_plan(speed: float, road_curvature=(0.0,)) -> PlanResult:
    return PlanResult(speed, speed + 10.0, (), reason="no candidate inside the roll-stability boundary")


TRIED = ({"duration_s": 3.0, "ltr_max": 0.95, "feasible": False}, {"duration_s": 4.0, "ltr_max": 0.6, "feasible": True})


def abort_ok(man, truck, t):
    back = quintic_path(speed=man.speed, lateral_offset=man.y_from - truck.y_rear).translated(truck.x_rear, truck.y_rear)
    return AbortResult(back, TRIED)


def abort_none(man, truck, t):
    return AbortResult(None, TRIED[:1])


def context(plan=plan_at, abort=abort_ok, **cfg) -> PolicyContext:
    return PolicyContext(PolicyConfig(**cfg), GEOM, 0.6, V, 0.05, decide, plan, abort, origin=0, target=1)


def obs(t=0.0, x=300.0, speed=V, lead=NONE, tl=NONE, tf=NONE, of=NONE) -> Observation:
    return Observation(time=t, x=x, y=GEOM.y_origin, speed=speed, accel=0.0, lane=0,
                       leaders=(lead, tl, NONE), followers=(of, tf, NONE), n_vehicles=4)


def truck_at(o: Observation, y=None, x_rear=None, settled=True) -> TruckNow:
    xr = o.x - GEOM.front_to_rear_axle if x_rear is None else x_rear
    return TruckNow(xr, GEOM.y_origin if y is None else y, xr + GEOM.front_to_rear_axle, o.speed, settled)


def run(state, o, ctx, **truck):
    return step(state, StepInput(o.time, o, truck_at(o, **truck)), ctx)


def lead_truck(gap, speed=70 / 3.6, vid="lead"):
    return Neighbour(vid, gap, speed, 0.0, 2.55, 16.5)


def kinds(res):
    return [k for k, _ in res.events]


def test_no_slower_leader_cruises():
    ctx = context()
    res = run(PolicyState(), obs(lead=lead_truck(60.0, speed=V)), ctx)
    assert res.state.mode == CRUISE and res.action.longitudinal == "cruise" and not res.events


def test_change_starts_at_speed_inside_the_window_and_not_before():
    ctx = context()
    far = run(PolicyState(), obs(lead=lead_truck(400.0)), ctx)
    assert far.state.mode == APPROACH and far.action.longitudinal == "cruise" and not far.events
    # braking point 60.3 m (100 -> 70 km/h at 2 m/s^2 ends at the 42.9 m following gap); the
    # window opens 4 s of travel above it, at 171.5 m
    early = run(far.state, obs(t=0.5, lead=lead_truck(200.0)), ctx)
    assert early.state.mode == APPROACH and "lane_change_start" not in kinds(early)
    near = run(early.state, obs(t=1.0, lead=lead_truck(90.0)), ctx)
    assert near.state.mode == CHANGING and kinds(near)[-2:] == ["plan", "lane_change_start"]
    assert (kinds(early) + kinds(near)).count("decision") == 1  # fired once, ahead of the window
    start = dict(near.events)["lane_change_start"]
    assert start["speed"] == pytest.approx(V) and start["gap_leader"] == 90.0
    assert start["D_sp"] < start["start_gap_needed"] < 90.0  # the path needs more than eq 7 gives
    man = near.action.start
    assert man is not None and near.action.longitudinal == "manoeuvre" and man.kind == "lane_change"
    # the path is placed ahead of the rear axle by the run-in the boundary assumed, on the origin lane
    assert man.path.x[0] == pytest.approx(300.0 - 7.0 + V + 10.0) and man.path.y[0] == pytest.approx(GEOM.y_origin)
    assert man.path.y[-1] == pytest.approx(GEOM.y_target)


def test_a_wanted_change_holds_the_speed_to_the_braking_point_then_brakes_to_the_following_gap():
    ctx = context()
    blocker = Neighbour("blk", -5.0, V, 0.0, 2.55, 16.5)  # alongside in the target lane: no start
    res = run(PolicyState(), obs(lead=lead_truck(150.0), tf=blocker), ctx)
    assert res.state.decided and res.action.longitudinal == "hold" and res.action.speed == pytest.approx(V)
    assert res.state.mode == APPROACH and res.action.braking.decel == 0.0
    # inside the braking point (60.3 m) the truck brakes itself at about plan_decel, service braking
    res = run(res.state, obs(t=0.05, lead=lead_truck(58.0), tf=blocker), ctx)
    assert res.state.mode == FOLLOW and res.action.longitudinal == "hold"
    assert 2.0 < res.action.braking.decel < 2.5 and not res.action.braking.emergency
    assert res.action.speed == pytest.approx(V - res.action.braking.decel * 0.05)
    assert res.record["braking"] == res.action.braking.decel
    # once at the leader's speed, or inside the following gap, SUMO's car following drives
    matched = run(res.state, obs(t=0.1, speed=70 / 3.6 + 0.1, lead=lead_truck(45.0), tf=blocker), ctx)
    assert matched.action.longitudinal == "cruise"
    inside = run(res.state, obs(t=0.1, lead=lead_truck(40.0), tf=blocker), ctx)
    assert inside.action.longitudinal == "cruise"


def test_no_hold_on_a_leader_braking_harder_than_the_braking_point_assumes():
    """A leader braking at 2.5 m/s^2 may be braking to a stop: SUMO's car following brakes for it (a
    hold at the truck's speed, whose prediction and the guard's look 1-2 s ahead, began braking 3 s
    late on mu 0.3 and the truck hit the leader); a leader easing off at 1 m/s^2 is still held on to
    the braking point."""
    ctx = context()
    blocker = Neighbour("blk", -5.0, V, 0.0, 2.55, 16.5)
    res = run(PolicyState(), obs(lead=lead_truck(150.0), tf=blocker), ctx)
    assert res.state.decided and res.action.longitudinal == "hold"
    hard = replace(lead_truck(140.0), accel=-2.5, accel_now=-2.5)
    braking = run(res.state, obs(t=0.05, lead=hard, tf=blocker), ctx)
    assert braking.action.longitudinal == "cruise" and braking.action.braking.decel == 0.0
    gentle = replace(lead_truck(140.0), accel=-1.0, accel_now=-1.0)
    easing = run(res.state, obs(t=0.05, lead=gentle, tf=blocker), ctx)
    assert easing.action.longitudinal == "hold"


def test_without_a_wanted_change_sumo_drives_the_approach():
    ctx = context()
    # 95 km/h ahead: the fuzzy decision does not ask for a change, SUMO's car following drives
    res = run(PolicyState(), obs(lead=lead_truck(120.0, speed=95 / 3.6)), ctx)
    assert not res.state.decided and res.action.longitudinal == "cruise"
    # the paper's reading holds its own way (down to eq 6's safety distance), not this one
    paper = context(start="paper")
    res = run(PolicyState(), obs(lead=lead_truck(150.0)), paper)
    assert res.action.longitudinal == "hold" and res.action.braking.decel == 0.0


def test_alternating_causes_of_postponement_are_logged_once_each():
    ctx = context()
    a = Neighbour("a", -5.0, V, 0.0, 2.55, 16.5)  # alongside, now seen as the follower, now as the leader
    s, logged = PolicyState(), []
    for i in range(6):
        tl, tf = (a, NONE) if i % 2 else (NONE, a)
        res = run(s, obs(t=0.05 * i, lead=lead_truck(90.0 - i), tl=tl, tf=tf), ctx)
        s = res.state
        logged += [e[1]["reason"] for e in res.events if e[0] == "lane_change_postponed"]
    assert len(logged) == 2 and "leader a" in " ".join(logged) and "follower a" in " ".join(logged)


def test_a_leader_too_close_for_the_path_is_not_passed():
    ctx = context()
    res = run(PolicyState(), obs(lead=lead_truck(30.0)), ctx)  # 30 m at 30 km/h closing: no path clears it
    assert res.state.mode == FOLLOW and res.action.longitudinal == "cruise"
    post = dict(res.events)["lane_change_postponed"]
    assert "path needs" in post["reason"] and post["start_gap_needed"] > 30.0


def test_blocked_target_lane_postpones_once_per_cause_and_follows():
    ctx = context()
    blocker = Neighbour("blk", -5.0, V, 0.0, 2.55, 16.5)  # alongside in the target lane
    s = PolicyState()
    logged = []
    for i in range(5):
        res = run(s, obs(t=0.05 * i, lead=lead_truck(90.0 - i), tf=blocker), ctx)
        s = res.state
        logged += [e for e in res.events if e[0] == "lane_change_postponed"]
    assert s.mode in (APPROACH, FOLLOW) and len(logged) == 1 and "blk" in logged[0][1]["reason"]
    res = run(s, obs(t=1.0, lead=lead_truck(85.0)), ctx)  # the blocker is gone
    assert res.state.mode == CHANGING


def test_no_roll_feasible_path_postpones():
    res = run(PolicyState(), obs(lead=lead_truck(90.0)), context(plan=no_plan))
    assert res.state.mode in (APPROACH, FOLLOW) and "roll-stability" in dict(res.events)["lane_change_postponed"]["reason"]


def test_paper_start_waits_for_d_sp_and_then_needs_a_clearing_path():
    ctx = context(start="paper")
    res = run(PolicyState(), obs(lead=lead_truck(120.0)), ctx)
    assert res.state.mode == APPROACH and not res.events  # E_steer < 0.5 at 120 m
    res = run(res.state, obs(t=1.0, lead=lead_truck(26.0)), ctx)  # fired, at D_sp, but the path cannot clear
    assert res.state.mode == FOLLOW and kinds(res)[0] == "decision" and "lane_change_postponed" in kinds(res)
    following = run(res.state, obs(t=5.0, speed=70 / 3.6, lead=lead_truck(22.0)), ctx)  # equal speeds
    assert following.state.mode == CHANGING


def _changing(ctx, gap=90.0):
    res = run(PolicyState(), obs(lead=lead_truck(gap)), ctx)
    assert res.state.mode == CHANGING
    return res.state


def during(s, offset: float, t: float = 2.0, **neighbours):
    """(observation, truck keywords) with the truck's front at ``offset`` from the origin lane along its path."""
    x_front = s.man.profile.x_at_offset(offset)
    x_rear = x_front - GEOM.front_to_rear_axle
    o = obs(t=t, x=x_front, lead=neighbours.pop("lead", lead_truck(100.0)), **neighbours)
    return o, {"x_rear": x_rear, "y": GEOM.y_origin + s.man.profile.offset_at(x_rear), "settled": False}


def test_follower_conflict_aborts_once_with_a_checked_path():
    ctx = context()
    s = _changing(ctx)
    fast = Neighbour("f", 8.0, V + 12.0, 0.0, 1.8, 4.5)  # closes 12 m/s from 8 m: TTC 0.7 s
    o, kw = during(s, 0.8, tf=fast)
    res = run(s, o, ctx, **kw)
    assert res.state.mode == ABORTING and kinds(res) == ["lane_change_abort"]
    ab = res.action.start
    assert ab.kind == "abort" and ab.path.y[-1] == pytest.approx(GEOM.y_origin) and res.state.aborts == 1
    assert dict(res.events)["lane_change_abort"]["abort_candidates"] == list(TRIED)  # what the abort service tried
    # a second conflict in the same attempt does not abort again
    o2, kw2 = during(s, 1.0, t=2.5, tf=fast)
    res2 = run(res.state, o2, ctx, **{**kw2, "y": kw["y"] - 0.1})
    assert res2.state.mode == ABORTING and "lane_change_abort" not in kinds(res2)


def test_no_abort_without_a_roll_feasible_abort_path_or_late_in_the_change():
    fast = Neighbour("f", 8.0, V + 12.0, 0.0, 1.8, 4.5)
    ctx = context(abort=abort_none)
    s = _changing(ctx)
    o, kw = during(s, 0.8, tf=fast)
    res = run(s, o, ctx, **kw)
    conflict = dict(res.events)["lane_conflict"]
    assert res.state.mode == CHANGING and conflict["why_not_abort"].startswith("no abort path")
    assert conflict["abort_candidates"] == list(TRIED[:1])  # the refused candidates are in the event
    ctx = context()
    s = _changing(ctx)
    o, kw = during(s, 2.8, tf=fast)
    res = run(s, o, ctx, **kw)
    conflict = dict(res.events)["lane_conflict"]
    assert res.state.mode == CHANGING and "progress" in conflict["why_not_abort"]
    assert "abort_candidates" not in conflict  # no abort path was asked for


def test_no_abort_that_would_leave_the_truck_in_the_followers_lane_past_its_ttc():
    ctx = context()
    s = _changing(ctx)
    fast = Neighbour("f", 8.0, V + 12.0, 0.0, 1.8, 4.5)  # TTC 0.7 s
    o, kw = during(s, 1.8, tf=fast)  # the footprint is about 1 m deep in the target lane
    assert abs(kw["y"] - GEOM.y_origin) - GEOM.intrusion_offset > 0.5
    res = run(s, o, ctx, **kw)
    conflict = dict(res.events)["lane_conflict"]
    assert res.state.mode == CHANGING and "completing" in conflict["why_not_abort"]
    assert "after the follower's time to collision 0.7 s" in conflict["why_not_abort"]


def test_shortfall_inside_the_hysteresis_band_does_not_abort():
    ctx = context()
    s = _changing(ctx)
    # TTC about 2.3 s: below the enter threshold (3 s) but above keep (1.8 s)
    mild = Neighbour("m", 23.0, V + 10.0, 0.0, 1.8, 4.5)
    o, kw = during(s, 0.8, tf=mild)
    res = run(s, o, ctx, **kw)
    assert res.state.mode == CHANGING and not res.events


def test_target_leader_conflict_brakes_when_service_braking_resolves_it_else_aborts():
    ctx = context()
    s = _changing(ctx)
    close = Neighbour("c", 6.0, V - 2.0, 0.0, 1.8, 4.5)  # cut in 6 m ahead, 2 m/s slower
    o, kw = during(s, 0.8, tl=close)
    res = run(s, o, ctx, **kw)
    assert res.state.mode == CHANGING and "service braking resolves" in dict(res.events)["lane_conflict"]["why_not_abort"]
    assert res.action.braking.needed == ctx.cfg.service_decel and not res.action.braking.emergency
    assert res.action.braking.decel == pytest.approx(ctx.cfg.brake_jerk * ctx.dt)  # the command rises at the jerk limit
    assert res.action.speed < V
    # a slow car cutting in 15 m ahead would take an emergency stop: the change aborts instead
    slow = Neighbour("c", 15.0, V - 8.0, 0.0, 1.8, 4.5)
    o, kw = during(s, 0.8, tl=slow)
    assert run(s, o, ctx, **kw).state.mode == ABORTING


def test_manoeuvre_end_then_settle_then_cruise():
    ctx = context()
    s = _changing(ctx)
    x_end = s.man.x_end
    end = run(s, obs(t=6.0, x=x_end + 7.0), ctx, x_rear=x_end + 0.01, y=GEOM.y_target, settled=False)
    assert end.state.mode == DONE and kinds(end) == ["lane_change_end"] and end.action.longitudinal == "manoeuvre"
    unsettled = run(end.state, obs(t=6.1, x=x_end + 9.0), ctx, x_rear=x_end + 2.0, y=GEOM.y_target, settled=False)
    assert unsettled.action.longitudinal == "manoeuvre"
    settled = run(unsettled.state, obs(t=9.0, x=x_end + 90.0), ctx, x_rear=x_end + 83.0, y=GEOM.y_target)
    assert settled.state.mode == DONE and settled.action.longitudinal == "cruise"


def test_abort_end_waits_then_a_new_attempt_until_the_limit():
    ctx = context(max_attempts=2)
    s = _changing(ctx)
    ab_state = replace(s, mode=ABORTING, man=replace(s.man, kind="abort"), aborts=1)
    end = run(ab_state, obs(t=5.0, x=s.man.x_end + 7.0, lead=lead_truck(60.0)), ctx, x_rear=s.man.x_end + 0.1)
    assert end.state.mode == FOLLOW and kinds(end) == ["abort_end"] and end.state.retry_at == pytest.approx(7.0)
    early = run(end.state, obs(t=6.0, lead=lead_truck(60.0)), ctx)
    assert early.state.mode in (APPROACH, FOLLOW) and early.action.start is None  # not before retry_at
    second = run(early.state, obs(t=7.5, lead=lead_truck(90.0)), ctx)
    assert second.state.mode == CHANGING and second.state.attempt == 2
    exhausted = replace(second.state, mode=FOLLOW, man=None, retry_at=0.0, decided=False)
    last = run(exhausted, obs(t=20.0, lead=lead_truck(90.0)), ctx)
    assert last.state.mode != CHANGING and last.action.start is None  # max_attempts reached


def test_another_leader_cancels_the_decision():
    ctx = context()
    blocker = Neighbour("blk", -5.0, V, 0.0, 2.55, 16.5)
    s = run(PolicyState(), obs(lead=lead_truck(90.0), tf=blocker), ctx).state
    assert s.decided and s.leader == "lead"
    res = run(s, obs(t=0.1, lead=lead_truck(300.0, vid="other"), tf=blocker), ctx)
    assert "decision_cancelled" in kinds(res) and res.state.leader in ("", "other")
    gone = run(res.state, obs(t=0.2), ctx)
    assert gone.state.mode == CRUISE and not gone.state.decided


def test_a_gap_another_vehicle_announced_it_takes_is_not_started_into():
    ctx = context()
    entering = Neighbour("e", -3.0, V, 0.0, 1.8, 4.5)  # signalling towards the target lane, alongside
    o = replace(obs(lead=lead_truck(90.0)), announced_leaders=(lead_truck(90.0), NONE, NONE),
                announced_followers=(NONE, entering, NONE))
    res = run(PolicyState(), o, ctx)
    assert res.state.mode != CHANGING and "e" in dict(res.events)["lane_change_postponed"]["reason"]
    # once started, only vehicles physically in the lane count (a blinker alone never aborts)
    started = run(PolicyState(), obs(lead=lead_truck(90.0)), ctx).state
    o2, kw = during(started, 0.8)
    o2 = replace(o2, announced_followers=(NONE, Neighbour("e", 2.0, V + 10.0, 0.0, 1.8, 4.5), NONE))
    assert run(started, o2, ctx, **kw).state.mode == CHANGING


def test_a_conflict_before_the_truck_has_moved_cancels_instead_of_aborting():
    ctx = context()
    s = _changing(ctx)
    fast = Neighbour("f", 8.0, V + 12.0, 0.0, 1.8, 4.5)
    o = obs(t=0.1, x=300.0 + V * 0.1, lead=lead_truck(88.0), tf=fast)  # still on the straight run-in
    res = run(s, o, ctx, settled=False)
    assert kinds(res) == ["lane_change_cancelled"] and res.state.mode == FOLLOW
    assert res.action.longitudinal == "cruise" and res.action.start is None  # SUMO drives again at once
    assert res.state.aborts == 0 and res.state.attempt == 1 and res.state.retry_at == pytest.approx(0.1 + 2.0)


def test_a_change_feasible_only_slower_slows_the_truck_then_starts():
    """Speed as part of the plan: no option at 100 km/h, one at 80 km/h -> cruise at 80, then change."""
    slow = 80 / 3.6

    def plan(speed, road_curvature):
        if speed <= slow + 1e-9:
            return plan_at(speed)
        return PlanResult(speed, speed + 10.0, (), reason="no candidate inside the roll-stability boundary", slow_to=slow)

    ctx = context(plan=plan)
    res = run(PolicyState(), obs(lead=lead_truck(200.0, speed=60 / 3.6)), ctx)
    assert res.state.speed_cap == pytest.approx(slow) and res.action.longitudinal == "cruise"
    assert res.action.speed == pytest.approx(slow)
    red = dict(res.events)["speed_reduction"]
    assert red["to"] == pytest.approx(slow) and red["speed"] == pytest.approx(V)
    again = run(res.state, obs(t=0.05, lead=lead_truck(199.0, speed=60 / 3.6)), ctx)
    assert "speed_reduction" not in kinds(again)  # logged once
    at_speed = run(again.state, obs(t=6.0, speed=slow, lead=lead_truck(90.0, speed=60 / 3.6)), ctx)
    assert at_speed.state.mode == CHANGING and at_speed.state.speed_cap == float("inf")
    assert dict(at_speed.events)["lane_change_start"]["speed"] == pytest.approx(slow)


def test_the_speed_cap_is_lifted_when_the_slower_leader_is_gone():
    slow = 80 / 3.6
    ctx = context(plan=lambda v, k: PlanResult(v, v + 10.0, (), reason="none at this speed", slow_to=slow))
    res = run(PolicyState(), obs(lead=lead_truck(200.0, speed=60 / 3.6)), ctx)
    assert res.action.speed == pytest.approx(slow)
    gone = run(res.state, obs(t=1.0, lead=NONE), ctx)
    assert gone.state.mode == CRUISE and gone.action.speed == pytest.approx(V) and gone.state.speed_cap == float("inf")


def test_no_speed_known_keeps_the_set_speed():
    res = run(PolicyState(), obs(lead=lead_truck(200.0, speed=60 / 3.6)), context(plan=no_plan))
    assert res.state.speed_cap == float("inf") and res.action.speed == pytest.approx(V)
    assert "speed_reduction" not in kinds(res)


def test_the_plan_service_is_asked_at_the_road_curvature_of_the_step_input():
    """The road's curvature reaches the planner only through the StepInput, on every plan asked for."""
    asked = []

    def plan(speed, road_curvature):
        asked.append((speed, road_curvature))
        return plan_at(speed)

    ctx = context(plan=plan)
    kappa = (1.2e-3, 1.25e-3)  # a clothoid ahead: both ends of the range
    o = obs(lead=lead_truck(90.0))
    res = step(PolicyState(), StepInput(o.time, o, truck_at(o), kappa), ctx)
    assert res.state.mode == CHANGING and asked and all(k == kappa for _, k in asked)
    asked.clear()
    step(PolicyState(), StepInput(o.time, o, truck_at(o)), ctx)  # the default: the straight road
    assert asked and all(k == (0.0,) for _, k in asked)


def _checked_plan(ok_by_index: dict[int, bool], calls: list[int]):
    """Two options, cheapest first; each carries a check that says what ``ok_by_index`` says (and logs its call)."""
    def check_of(i):
        def check():
            calls.append(i)
            return {"index": i, "ok": ok_by_index[i], "ltr_max": 0.6 if ok_by_index[i] else 0.93, "status": "ok"}
        return check

    def plan(speed, road_curvature=(0.0,)):
        opts = (PathOption.of(21, PATH, 1.0, check_of(21)), PathOption.of(22, PATH, 2.0, check_of(22)))
        return PlanResult(speed, speed * 1.0 + 10.0, opts, info={"boundary": "test"})
    return plan


def test_the_option_the_roll_model_rejects_is_not_committed_and_the_next_one_is():
    calls: list[int] = []
    ctx = context(plan=_checked_plan({21: False, 22: True}, calls))
    res = run(PolicyState(), obs(lead=lead_truck(90.0)), ctx)
    assert res.state.mode == CHANGING and res.action.start.option == 22
    start = dict(res.events)["lane_change_start"]
    assert start["candidate"] == 22 and start["plan_check"]["ok"]
    assert [c["index"] for c in start["plan_check_rejected"]] == [21]
    assert calls == [21, 22]  # checked cheapest first, only up to the one committed


def test_when_the_roll_model_rejects_every_option_that_fits_the_change_waits_and_says_why():
    ctx = context(plan=_checked_plan({21: False, 22: False}, []))
    res = run(PolicyState(), obs(lead=lead_truck(90.0)), ctx)
    assert res.state.mode != CHANGING and res.action.start is None
    post = dict(res.events)["lane_change_postponed"]
    assert "roll model rejected" in post["reason"] and len(post["plan_check"]) == 2


def test_an_option_that_does_not_fit_the_gap_is_not_checked():
    calls: list[int] = []
    ctx = context(plan=_checked_plan({21: True, 22: True}, calls))
    run(PolicyState(), obs(lead=lead_truck(400.0)), ctx)  # far ahead: the window is not reached, nothing is committed
    assert calls == []


def test_no_roll_model_check_while_the_target_lane_refuses_the_start():
    calls: list[int] = []
    ctx = context(plan=_checked_plan({21: True, 22: True}, calls))
    blocker = Neighbour("blk", -5.0, V, 0.0, 2.55, 16.5)  # alongside in the target lane
    res = run(PolicyState(), obs(lead=lead_truck(90.0), tf=blocker), ctx)
    assert res.state.mode != CHANGING and calls == []  # the costly check waits for a start the traffic allows
