"""Tests of the vectorised PSO (eq 11-13) and of its optimum of the path fitness (eq 14-16)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from stplan.cluster import DEFAULT_BOUNDS, fitness, optimise_ratio
from stplan.errors import InputError
from stplan.pso import C1, C2, W_END, W_START, inertia_weight, pso_minimize


def sphere(x):
    return ((x - 0.3) ** 2).sum(axis=1)


def rosenbrock(x):
    return (1 - x[:, 0]) ** 2 + 100 * (x[:, 1] - x[:, 0] ** 2) ** 2


def rastrigin(x):
    return 10 * x.shape[1] + (x**2 - 10 * np.cos(2 * np.pi * x)).sum(axis=1)


def test_paper_constants():
    assert (C1, C2, W_START, W_END) == (1.3, 1.7, 0.9, 0.4)


def test_inertia_schedule_is_eq13_concave_quadratic():
    n = np.arange(0, 101)
    w = inertia_weight(n, 100)
    assert w[0] == pytest.approx(0.9) and w[-1] == pytest.approx(0.4)
    assert w[50] == pytest.approx(0.9 - 0.5 * 0.25)
    assert np.all(np.diff(w) < 0)
    # concave: decreases slowly first, fast later
    assert np.all(np.diff(w, 2) < 0)


def test_minimises_sphere_and_rosenbrock():
    res = pso_minimize(sphere, [-5, -5, -5], [5, 5, 5], n_particles=30, n_iter=200, rng=np.random.default_rng(1))
    np.testing.assert_allclose(res.x, 0.3, atol=1e-6)
    res = pso_minimize(rosenbrock, [-2, -1], [2, 3], n_particles=40, n_iter=400, rng=np.random.default_rng(2))
    np.testing.assert_allclose(res.x, [1.0, 1.0], atol=1e-3)
    assert res.n_evaluations == 40 * 401


def test_finds_global_minimum_of_rastrigin_2d():
    hits = 0
    for seed in range(5):
        res = pso_minimize(rastrigin, [-5.12, -5.12], [5.12, 5.12], n_particles=40, n_iter=200, rng=np.random.default_rng(seed))
        hits += res.f < 1e-6
    assert hits >= 4  # multimodal: the swarm escapes the local minima nearly always


def test_history_is_monotone_and_ends_at_result():
    res = pso_minimize(rastrigin, [-5.12] * 2, [5.12] * 2, n_particles=20, n_iter=50, rng=np.random.default_rng(3))
    assert res.history.shape == (51,)
    assert np.all(np.diff(res.history) <= 0)
    assert res.history[-1] == res.f == pytest.approx(float(rastrigin(res.x[None])[0]))


def test_same_seed_same_run_different_seed_different_run():
    a = pso_minimize(rastrigin, [-5.12] * 2, [5.12] * 2, n_particles=10, n_iter=5, rng=np.random.default_rng(7))
    b = pso_minimize(rastrigin, [-5.12] * 2, [5.12] * 2, n_particles=10, n_iter=5, rng=np.random.default_rng(7))
    c = pso_minimize(rastrigin, [-5.12] * 2, [5.12] * 2, n_particles=10, n_iter=5, rng=np.random.default_rng(8))
    np.testing.assert_array_equal(a.history, b.history)
    assert not np.array_equal(a.history, c.history)


@pytest.mark.parametrize("mode", ["clip", "reflect"])
def test_particles_stay_in_bounds_and_reach_an_optimum_on_the_bound(mode):
    seen = []

    def f(x):
        seen.append(x.copy())
        return (x[:, 0] - 3.0) ** 2 + x[:, 1] ** 2  # constrained optimum at x0 = 1 (upper bound)

    res = pso_minimize(f, [-1, -1], [1, 1], n_particles=20, n_iter=150, rng=np.random.default_rng(4), bounds=mode)
    allx = np.concatenate(seen)
    assert np.all(allx >= -1) and np.all(allx <= 1)
    assert res.x[0] == pytest.approx(1.0, abs=1e-6 if mode == "clip" else 1e-3)
    assert res.x[1] == pytest.approx(0.0, abs=1e-3)


def test_nonfinite_objective_values_are_ignored():
    def f(x):
        out = sphere(x)
        out[x[:, 0] < 0] = np.nan
        return out

    res = pso_minimize(f, [-1, -1], [1, 1], n_particles=20, n_iter=100, rng=np.random.default_rng(5))
    np.testing.assert_allclose(res.x, 0.3, atol=1e-5)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(lower=[0, 0], upper=[1]),
        dict(lower=[1, 0], upper=[0, 1]),
        dict(lower=[0, 0], upper=[1, np.inf]),
        dict(lower=[0, 0], upper=[1, 1], n_particles=1),
        dict(lower=[0, 0], upper=[1, 1], n_iter=0),
        dict(lower=[0, 0], upper=[1, 1], bounds="wrap"),
    ],
)
def test_bad_arguments_raise_input_error(kwargs):
    with pytest.raises(InputError):
        pso_minimize(sphere, rng=np.random.default_rng(0), **kwargs)


# ---------------------------------------------------------------------- the paper's problem
_GRID_K1 = np.linspace(DEFAULT_BOUNDS[0][0], DEFAULT_BOUNDS[0][1], 121)
_GRID_K2 = np.linspace(DEFAULT_BOUNDS[1][0], DEFAULT_BOUNDS[1][1], 151)


def brute_force_optimum(ratio):
    """Dense-grid minimum of the fitness, polished by L-BFGS-B inside the bounds (the true optimum)."""
    k = np.stack(np.meshgrid(_GRID_K1, _GRID_K2, indexing="ij"), axis=-1).reshape(-1, 2)
    f = fitness(k, ratio)
    best = k[np.argmin(f)]
    res = minimize(
        lambda z: float(fitness(z[None], ratio)[0]), best, method="L-BFGS-B", bounds=DEFAULT_BOUNDS,
        options={"ftol": 1e-15, "gtol": 1e-11},
    )
    assert res.fun <= f.min() + 1e-12  # polishing never makes it worse than the grid
    return res.x, res.fun, float(f.min())


@pytest.mark.parametrize("ratio", [100.0, 1000.0, 10000.0])
def test_pso_reaches_the_brute_force_optimum_of_the_path_fitness(ratio):
    k_opt, f_opt, f_grid = brute_force_optimum(ratio)
    res = optimise_ratio(ratio, np.random.default_rng(11))
    assert res.f <= f_opt * (1 + 1e-3)
    assert res.f <= f_grid  # at least as good as the dense grid itself
    # the optimum is interior and well defined: the PSO lands on the same (k1, k2)
    np.testing.assert_allclose(res.x, k_opt, rtol=1e-3)


def test_optimal_splines_get_longer_and_gentler_with_the_curvature_weight():
    ks = [optimise_ratio(r, np.random.default_rng(0), n_iter=100).x for r in (100.0, 1000.0, 10000.0)]
    x_len = [2 * k[0] + k[1] for k in ks]
    assert x_len[0] < x_len[1] < x_len[2]
