"""The plan-level evaluation (stplan.stability.plan_level): held-out conditions, plans driven in the roll model."""
from __future__ import annotations

import numpy as np
import pytest

from stplan.stability.plan_level import RADIUS_M, evaluate_plans, plan_conditions, plan_level_lines


def test_conditions_cover_the_straight_road_and_both_curves_both_ways_and_are_seeded():
    c = plan_conditions(400)
    assert len(c) == 400 and c.equals(plan_conditions(400)) and not c.equals(plan_conditions(400, seed=1))
    straight = c["road_curvature"] == 0.0
    assert 0.18 < straight.mean() < 0.32
    radius = 1.0 / c.loc[~straight, "road_curvature"].abs()
    assert radius.min() >= RADIUS_M[0] * (1 - 1e-9) and radius.max() <= RADIUS_M[1] * (1 + 1e-9)
    assert (radius < 500).any() and (radius > 1000).any()
    assert set(np.sign(c.loc[~straight, "road_curvature"])) == {-1.0, 1.0} and set(c["side"]) == {-1.0, 1.0}
    assert c["mu"].between(0.2, 1.0).all() and c["speed"].between(50 / 3.6, 110 / 3.6).all()
    assert c["payload_kg"].between(0.0, 40_000.0).all()


@pytest.fixture(scope="module")
def shipped():
    from stplan.stability.artefact import load_model

    return load_model(None)


def test_checked_plans_hold_in_the_roll_model_on_held_out_conditions(shipped):
    rep = evaluate_plans(shipped, 6, progress=False)
    rows = rep["rows"]
    assert rep["conditions"] == 6 and len(rows) == 6
    made = rows["checked_chosen"] >= 0
    assert made.any() and (rows.loc[made, "checked_ltr_max"] < 0.9).all() and not rows.loc[made, "checked_rejected"].any()
    assert rep["checked"]["rejected"] == 0 and rep["goal"]["met"]
    assert rep["check"]["checks"] >= rep["in_surrogate_domain"] > 0  # a checked plan in the domain: one check at least
    text = "\n".join(plan_level_lines(rep))
    assert "surrogate alone" in text and "plan check" in text and "met" in text
