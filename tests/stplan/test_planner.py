"""Planner: boundary verdicts, cost ranking, direction, CLI contract."""
import json
from dataclasses import dataclass

import numpy as np
import pytest

from stplan.cli import main
from stplan.cluster import load_cluster
from stplan.errors import InputError
from stplan.planner import BoundaryVerdict, Planner, StabilityBoundary, UnconstrainedBoundary, make_boundary


@dataclass(frozen=True)
class CurvatureBoundary:
    """A simple deterministic boundary for the tests: feasible iff max |curvature| < limit.

    LTR of a lane change grows with the path's peak curvature, so this orders the
    candidates like the physical boundaries do; it lets the planner logic be tested
    without the roll model.
    """

    limit: float
    name: str = "curvature-test"
    threshold: float = 0.9

    def evaluate(self, paths, ratios, mu, speed, payload_kg):
        kmax = np.array([p.max_abs_curvature for p in paths])
        est = 0.9 * kmax / self.limit
        return BoundaryVerdict(ltr_max=est, upper=est, feasible=est < self.threshold)


@pytest.fixture(scope="module")
def cluster():
    return load_cluster()


def test_unconstrained_plan_chooses_lowest_total_cost(cluster):
    p = Planner(cluster, UnconstrainedBoundary()).plan(0.6, 100 / 3.6, 40_000)
    assert p.boundary == "unconstrained"
    assert p.feasible_count == len(cluster.ratios)
    totals = [c.cost["total"] for c in p.candidates]
    assert p.chosen == int(np.argmin(totals))
    assert all(np.isnan(c.ltr_max) for c in p.candidates)
    # normalised over the feasible set: each term's maximum is exactly 1
    for term in ("comfort", "speed", "offset", "efficiency"):
        assert max(c.cost[term] for c in p.candidates) == pytest.approx(1.0)
    assert p.chosen_path is p.paths[p.chosen]


def test_boundary_excludes_candidates_and_choice_is_feasible(cluster):
    kmax = np.sort([pth.max_abs_curvature for pth in cluster.paths()])
    limit = float(kmax[len(kmax) // 2])  # about half the cluster feasible
    planner = Planner(cluster, CurvatureBoundary(limit))
    assert isinstance(planner.boundary, StabilityBoundary)
    p = planner.plan(0.6, 25.0, 20_000)
    assert 0 < p.feasible_count < len(cluster.ratios)
    assert p.candidates[p.chosen].feasible
    feasible_totals = [c.cost["total"] for c in p.candidates if c.feasible]
    assert p.candidates[p.chosen].cost["total"] == pytest.approx(min(feasible_totals))


def test_nothing_feasible_gives_no_choice(cluster):
    p = Planner(cluster, CurvatureBoundary(1e-9)).plan(0.6, 25.0, 20_000)
    assert p.chosen is None and p.chosen_path is None and p.feasible_count == 0
    assert p.to_dict()["chosen"] is None


def test_right_lane_change_is_the_mirror_image(cluster):
    planner = Planner(cluster)
    left = planner.plan(0.9, 25.0, 0.0)
    right = planner.plan(0.9, 25.0, 0.0, lateral_offset=-left.lateral_offset)
    assert right.chosen == left.chosen
    assert np.allclose(right.chosen_path.y, -left.chosen_path.y)
    assert right.candidates[right.chosen].cost == left.candidates[left.chosen].cost
    with pytest.raises(InputError):
        planner.plan(0.9, 25.0, 0.0, lateral_offset=1.0)


@pytest.mark.parametrize("mu,speed,load", [(0.0, 25.0, 0.0), (1.3, 25.0, 0.0), (0.5, -1.0, 0.0), (0.5, 25.0, -1.0), (0.5, 25.0, 41_000.0), (float("nan"), 25.0, 0.0)])
def test_bad_conditions_are_input_errors(cluster, mu, speed, load):
    with pytest.raises(InputError):
        Planner(cluster).plan(mu, speed, load)


def test_unknown_boundary_name():
    with pytest.raises(InputError):
        make_boundary("magic")


def test_cli_plan_json_contract(capsys):
    rc = main(["plan", "--mu", "0.6", "--load", "40", "--speed", "100", "--boundary", "unconstrained", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert out["boundary"] == "unconstrained"
    assert isinstance(out["chosen"], int)
    cand = out["candidates"][out["chosen"]]
    for key in ("ratio", "k1", "k2", "length", "mean_curvature", "ltr_max", "feasible"):
        assert key in cand
    assert set(cand["cost"]) >= {"comfort", "speed", "offset", "efficiency", "total"}


def _plan_json(capsys, *args) -> dict:
    rc = main(["plan", "--mu", "0.9", "--load", "40", "--speed", "90", "--fixed-speed", "--json", *args])
    assert rc == 0
    return json.loads(capsys.readouterr().out)


def test_cli_plan_payload_cg_is_planned_on_the_physics_boundary(capsys):
    """A higher payload CG loads the same paths more (the roll moment's arm): every candidate's LTR_max is at
    least that of the default rule's, and some are higher; the surrogate, which knows the rule only, is refused."""
    low = _plan_json(capsys, "--payload-cg", "1.6")
    high = _plan_json(capsys, "--payload-cg", "2.6")
    assert low["boundary"] == high["boundary"] == "physics"
    lo = np.array([c["ltr_max"] for c in low["candidates"]])
    hi = np.array([c["ltr_max"] for c in high["candidates"]])
    assert np.all(hi >= lo - 1e-9) and np.any(hi > lo + 0.02)
    assert main(["plan", "--mu", "0.9", "--load", "40", "--speed", "90", "--payload-cg", "2.0", "--boundary", "surrogate"]) == 2
    err = capsys.readouterr().err
    assert "default payload CG" in err and err.count("\n") == 1


@pytest.mark.parametrize("args", [["--mu", "1.5", "--load", "40", "--speed", "100"], ["--mu", "0.6", "--load", "-1", "--speed", "100"], ["--mu", "0.6", "--load", "40", "--speed", "-5"], ["--mu", "0.6", "--load", "40", "--speed", "100", "--bogus"]])
def test_cli_plan_bad_arguments_one_line_exit_2(capsys, args):
    rc = main(["plan", *args])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("error: ") and err.count("\n") == 1


def test_cli_warnings_are_one_line(capsys):
    import warnings

    from stplan.cli import _show_warning

    _show_warning(UserWarning("surrogate trained on roll model abc,\n current def"), UserWarning, "x.py", 1)
    err = capsys.readouterr().err
    assert err == "warning: surrogate trained on roll model abc, current def\n"
    assert warnings.showwarning is not None
