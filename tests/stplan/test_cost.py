"""Cost terms of eq 29-33 against analytic values of a quintic lane change."""
import numpy as np
import pytest

from stplan.cost import CostWeights, cost_terms, normalise_terms, path_integrals, total_cost
from stplan.path import ReferencePath

W = 3.75


def quintic(x_len: float, n: int = 4001) -> ReferencePath:
    x = np.linspace(0.0, x_len, n)
    s = x / x_len
    y = W * (10 * s**3 - 15 * s**4 + 6 * s**5)
    return ReferencePath.from_xy(x, y, name="quintic-test", params={})


def test_jerk_integral_matches_analytic_quintic():
    # y''' = W/X^3 (60 - 360 s + 360 s^2); integral of its square over x is 720 W^2 / X^5
    x_len = 80.0
    integ = path_integrals([quintic(x_len)])
    assert integ.jerk_sq[0] == pytest.approx(720 * W**2 / x_len**5, rel=0.01)
    assert integ.x_length[0] == pytest.approx(x_len)


def test_speed_and_offset_integrals_match_quadrature():
    x_len = 60.0
    p = quintic(x_len)
    integ = path_integrals([p])
    xs = np.linspace(0, x_len, 200001)
    s = xs / x_len
    dy = W / x_len * (30 * s**2 - 60 * s**3 + 30 * s**4)
    y = W * (10 * s**3 - 15 * s**4 + 6 * s**5)
    assert integ.speed_dev[0] == pytest.approx(np.trapezoid(np.sqrt(1 + dy**2) - 1, xs), rel=1e-3)
    assert integ.offset_sq[0] == pytest.approx(np.trapezoid((y - W) ** 2, xs), rel=1e-3)


def test_terms_scale_with_speed_as_derived():
    integ = path_integrals([quintic(70.0)])
    a, b = cost_terms(integ, 20.0), cost_terms(integ, 30.0)
    assert b["comfort"][0] / a["comfort"][0] == pytest.approx((30 / 20) ** 5)
    assert b["speed"][0] == pytest.approx(a["speed"][0])
    assert b["offset"][0] / a["offset"][0] == pytest.approx(20 / 30)
    assert b["efficiency"][0] == pytest.approx(70.0 / 30.0)


def test_longer_manoeuvre_trades_comfort_for_duration_and_offset():
    integ = path_integrals([quintic(40.0), quintic(90.0)])
    t = cost_terms(integ, 25.0)
    assert t["comfort"][1] < t["comfort"][0]  # gentler
    assert t["speed"][1] < t["speed"][0]  # flatter path, path speed closer to v_r
    assert t["offset"][1] > t["offset"][0]  # longer away from the target centreline
    assert t["efficiency"][1] > t["efficiency"][0]


def test_normalisation_is_over_the_feasible_set():
    terms = {"comfort": np.array([4.0, 2.0, 1.0]), "speed": np.array([1.0, 1.0, 1.0]), "offset": np.array([0.0, 0.0, 0.0]), "efficiency": np.array([1.0, 2.0, 3.0])}
    mask = np.array([False, True, True])
    n = normalise_terms(terms, mask)
    assert n["comfort"].tolist() == [2.0, 1.0, 0.5]  # infeasible candidate may exceed 1
    assert n["offset"].tolist() == [0.0, 0.0, 0.0]  # all-zero term stays zero, no division by 0
    assert np.max(n["efficiency"][mask]) == 1.0
    total = total_cost(n, CostWeights(comfort=2.0, speed=0.0, offset=1.0, efficiency=1.0))
    assert total.tolist() == pytest.approx([4.0 + 1 / 3, 2.0 + 2 / 3, 1.0 + 1.0])


def test_weights_must_be_non_negative():
    with pytest.raises(ValueError):
        CostWeights(comfort=-1.0)
    with pytest.raises(ValueError):
        cost_terms(path_integrals([quintic(50.0)]), 0.0)
