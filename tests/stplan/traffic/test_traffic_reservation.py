"""Target-lane claims of controlled trucks (stplan.traffic.reservation, docs/fleet.md#two-trucks-one-gap-the-reservation-rule).

The conflicts of two claims by hand-made footprints, and the policy refusing a start whose own
claim conflicts with a held one (the state machine on the observations of test_traffic_machine).
"""
from __future__ import annotations

import pytest

from stplan.traffic import CHANGING, Claim, PolicyState, StepInput, conflicts, first_conflict, start_claim, step

from .test_traffic_machine import context, kinds, lead_truck, obs, truck_at

V = 25.0


def claim(owner, lane=1, t0=0.0, t1=10.0, x0=0.0, speed=V, length=22.3):
    return Claim(owner, lane, t0, t1, x0, speed, length)


def test_two_trucks_from_either_side_into_the_same_space_conflict_and_apart_they_do_not():
    a = claim("a", x0=300.0)
    assert conflicts(a, claim("b", x0=310.0))  # side by side, from lanes 0 and 2 into lane 1
    assert conflicts(a, claim("b", x0=300.0 + 22.3 + 10.0))  # 10 m ahead of a's front: under a 1 s headway
    assert not conflicts(a, claim("b", x0=300.0 + 22.3 + 30.0))  # 30 m, more than 1 s at 25 m/s, all along
    assert not conflicts(a, claim("b", lane=2, x0=310.0))  # another lane
    assert not conflicts(a, claim("b", t0=10.5, t1=20.0, x0=310.0))  # one after the other in time
    assert not conflicts(a, claim("a", x0=310.0))  # a truck does not conflict with itself


def test_a_faster_truck_that_would_close_in_or_pass_conflicts_over_the_common_time():
    slow = claim("slow", x0=400.0, speed=20.0)
    assert conflicts(slow, claim("fast", x0=340.0, speed=30.0))  # 37.7 m behind now, passes it within 10 s
    assert not conflicts(slow, claim("fast", x0=100.0, speed=30.0))  # 277.7 m behind: still 178 m behind at t1
    # the gap is linear in time: a follower that closes in only towards the end is caught at t1
    assert conflicts(slow, claim("fast", x0=260.0, speed=30.0, t1=10.0))  # 117.7 m behind, 17.7 m at t1 < 30 m


def test_start_claim_spans_the_change_and_its_settling():
    c = start_claim("a", 1, t=5.0, x_rear=293.0, x_front=300.0, x_end_rear=293.0 + 150.0, speed=25.0, length=22.3,
                    after_s=8.0)
    assert (c.lane, c.t0, c.x0) == (1, 5.0, 300.0) and c.t1 == pytest.approx(5.0 + 6.0 + 8.0)
    assert c.front(7.0) == pytest.approx(350.0)
    assert first_conflict(c, (claim("b", lane=2), claim("c", x0=300.0, t0=5.0, t1=9.0))).owner == "c"
    assert first_conflict(c, ()) is None


def test_a_start_into_a_space_another_truck_has_claimed_waits_and_says_by_whom():
    ctx = context()
    o = obs(t=1.0, lead=lead_truck(90.0))
    free = step(PolicyState(), StepInput(o.time, o, truck_at(o)), ctx)
    assert free.state.mode == CHANGING  # the same start without a claim held
    held = (claim("truck_7", lane=ctx.target, t0=0.5, t1=20.0, x0=o.x + 5.0),)
    res = step(PolicyState(), StepInput(o.time, o, truck_at(o), claims=held), ctx)
    assert res.state.mode != CHANGING and "lane_change_start" not in kinds(res)
    post = dict(res.events)["lane_change_postponed"]
    assert "reserved by truck_7" in post["reason"] and post["target_lane"]["conflict_with"] == "reservation"
    # a claim elsewhere on the road does not stop it
    far = (claim("truck_7", lane=ctx.target, t0=0.5, t1=20.0, x0=o.x + 2000.0),)
    assert step(PolicyState(), StepInput(o.time, o, truck_at(o), claims=far), ctx).state.mode == CHANGING
