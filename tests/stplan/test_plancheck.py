"""The plan-level guarantee (stplan.plancheck): the chosen candidate holds in the roll model it stands for.

Real components: the shipped cluster, the embedded roll model (the physics boundary) and the
shipped surrogate. The test boundary that calls every candidate feasible is the
unconstrained one, forced through the check: the planner must then choose what physics admits.
"""
from __future__ import annotations

import numpy as np
import pytest

from stplan.planner import Planner, UnconstrainedBoundary
from stplan.plancheck import PlanCheck, make_check
from stplan.vehicle.boundary import PhysicsBoundary

# a wet road, a full trailer, 100 km/h: the short, sharp candidates fail in the roll model
HARD = (0.3, 100 / 3.6, 40_000.0)


@pytest.fixture(scope="module")
def physics():
    return PhysicsBoundary()


def _physics_ok(planner, index, cond, physics, kappa=0.0):
    v = physics.evaluate([planner.paths[index]], planner.ratios[index:index + 1], *cond, road_curvature=kappa)
    return bool(v.feasible[0]), float(v.ltr_max[0])


def test_a_boundary_that_admits_everything_still_commits_only_what_the_roll_model_admits(physics):
    planner = Planner(boundary=UnconstrainedBoundary(), check=True)
    plan = planner.plan(*HARD)
    assert plan.chosen is not None and plan.checked_by == "physics"
    ok, ltr = _physics_ok(planner, plan.chosen, HARD, physics)
    assert ok and ltr < 0.9
    # every check before the chosen one was a rejection, of a cheaper candidate, now infeasible
    *rejected, passed = plan.checks
    assert passed.index == plan.chosen and passed.ok and rejected
    total = {c.index: c.cost["total"] for c in plan.candidates}
    for r in rejected:
        assert not r.ok and not plan.candidates[r.index].feasible and total[r.index] <= total[plan.chosen]
        assert not _physics_ok(planner, r.index, HARD, physics)[0]
    assert plan.to_dict()["plan_check"][-1]["index"] == plan.chosen


def test_checks_are_memoised_per_condition():
    planner = Planner(boundary=UnconstrainedBoundary(), check=True)
    planner.plan(*HARD)
    made = planner.checker.calls
    planner.plan(*HARD)
    assert planner.checker.calls == made and made >= 2
    planner.plan(HARD[0], HARD[1] - 1.0, HARD[2])  # another speed: checked anew
    assert planner.checker.calls > made


def test_auto_checks_a_learnt_boundary_only():
    assert make_check("auto", PhysicsBoundary()) is None
    assert make_check("auto", UnconstrainedBoundary()) is None
    assert make_check(False, PhysicsBoundary()) is None
    shared = PlanCheck()
    assert make_check(shared, UnconstrainedBoundary()) is shared
    assert isinstance(make_check(True, UnconstrainedBoundary()), PlanCheck)


def test_the_speed_search_settles_only_on_a_speed_whose_choice_passed_the_roll_model(physics):
    planner = Planner(boundary=UnconstrainedBoundary(), check=True)
    kappa = -1 / 500  # a change to the outside of a right-hand curve... in the canonical frame
    plan = planner.plan_speed(0.2, 110 / 3.6, 40_000.0, road_curvature=kappa)
    assert plan.chosen is not None
    ok, ltr = _physics_ok(planner, plan.chosen, (0.2, plan.speed, 40_000.0), physics, kappa)
    assert ok and ltr < 0.9


def test_a_candidate_that_fails_at_one_of_several_curvatures_fails_the_check(physics):
    check = PlanCheck(physics)
    planner = Planner(boundary=UnconstrainedBoundary(), check=check)
    i = 22  # the longest path: fine on the straight road at 0.3 / 40 t, at 70 km/h
    cond = (0.3, 70 / 3.6, 40_000.0)
    straight = check.check(planner.paths[i], i, *cond, curvatures=(0.0,))
    tight = check.check(planner.paths[i], i, *cond, curvatures=(0.0, 1 / 120))
    assert straight.ok and not tight.ok and tight.ltr_max >= straight.ltr_max


def test_the_shipped_surrogate_plan_is_checked_by_default(physics):
    planner = Planner(boundary="surrogate")
    assert planner.checker is not None
    plan = planner.plan_speed(0.2, 110 / 3.6, 40_000.0, lateral_offset=-abs(planner.paths[0].lateral_offset),
                              road_curvature=-1 / 500)
    assert plan.chosen is not None and plan.checks and plan.checks[-1].ok
    mirrored = -plan.road_curvature  # the canonical (left-changing) frame of a right change
    ok, ltr = _physics_ok(planner, plan.chosen, (0.2, plan.speed, 40_000.0), physics, mirrored)
    assert ok and np.isclose(ltr, plan.checks[-1].ltr_max)


def test_plan_command_says_no_check_was_needed_where_the_physics_fallback_judged(capsys):
    from stplan.cli import main

    # R 450 m lies outside the surrogate's curvature domain: its physics fallback judges every candidate
    assert main(["plan", "--mu", "1.0", "--load", "0", "--speed", "110", "--curve-radius", "450"]) == 0
    out = capsys.readouterr().out
    assert "plan check: none needed (the physics boundary judged every candidate)" in out
    assert "no candidate passed" not in out
