"""The payload CG as a seventh surrogate input and the ramp domain (issue 21): the dataset design, a
seven-feature model (artefact format 4) next to the six-feature one (format 3), and the boundary's domain.

Small sizes: the design without simulation, a tiny model trained for a few epochs on synthetic rows.
"""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from stplan.boundaries import make_boundary
from stplan.errors import ArtefactError, InputError
from stplan.stability.artefact import load_model, save_model
from stplan.stability.boundary import SurrogateBoundary
from stplan.stability.dataset import DEFAULT_DESIGN, DatasetDesign, default_cg, design_table
from stplan.stability.features import FEATURES, FEATURES_CG, MinMaxScaling

RATIOS = np.geomspace(150.0, 8_000.0, 5)  # inside the synthetic rows' w2 range


def test_a_cg_design_keeps_the_grid_on_the_default_rule_and_draws_the_cg_off_it():
    d = DatasetDesign(grid=(2, 2, 2), grid_kappa=(0.0,), n_heldout=60, n_calib=0, n_train=60, n_verdict=4,
                      payload_cg_range_m=(1.4, 2.6))
    df = design_table(RATIOS, d)
    grid = df[df["design"] == "grid"]
    np.testing.assert_allclose(grid["payload_cg_m"], default_cg(grid["payload_kg"]))
    off = df[df["design"] != "grid"]
    assert off["payload_cg_m"].between(1.4, 2.6).all() and off["payload_cg_m"].std() > 0.2
    # the verdict rows of one condition share its CG
    assert (df[df["design"] == "verdict"].groupby("condition")["payload_cg_m"].nunique() == 1).all()
    assert "payload_cg_m" not in design_table(RATIOS, DatasetDesign(grid=(2, 2, 2), n_heldout=5, n_calib=0, n_train=0,
                                                                    n_verdict=0)).columns  # the default: six features


def test_a_ramp_design_samples_tight_curves_at_the_speeds_they_can_be_driven_at():
    d = DatasetDesign(grid=(0, 0, 0), n_heldout=400, n_calib=0, n_train=0, n_verdict=0, speed_range_kmh=(30.0, 110.0),
                      kappa_range=(-1 / 150, 1 / 150), lateral_accel_max=3.0)
    df = design_table(RATIOS, d)
    ay = df["speed"] ** 2 * df["kappa_rel"].abs()
    assert ay.max() <= 3.0 + 1e-9 and df["speed"].min() >= 30 / 3.6 - 1e-9
    assert df["kappa_rel"].abs().max() > 0.9 / 150 and df["speed"].max() > 100 / 3.6  # still the whole range of each
    with pytest.raises(InputError, match="radius 150"):
        design_table(RATIOS, DatasetDesign(kappa_range=(-1 / 100, 1 / 100)))
    with pytest.raises(InputError, match="payload_cg_range_m"):
        design_table(RATIOS, DatasetDesign(payload_cg_range_m=(1.0, 2.0)))
    assert DEFAULT_DESIGN.lateral_accel_max == 0.0 and DEFAULT_DESIGN.payload_cg_range_m == ()


def _cg_frame(make_frame) -> pd.DataFrame:
    """The synthetic rows with a payload CG that raises the target (the roll moment's arm)."""
    df = make_frame(n_grid=500, n_held=80, n_calib=200, seed=3)
    rng = np.random.default_rng(4)
    df.insert(3, "payload_cg_m", rng.uniform(1.3, 2.6, len(df)))
    ok = ~df["failure"]
    df.loc[ok, "ltr_max"] = np.minimum(1.0, df.loc[ok, "ltr_max"] * (0.7 + 0.2 * df.loc[ok, "payload_cg_m"]))
    return df


@pytest.fixture(scope="module")
def cg_model(make_frame, tiny_config):
    from stplan.stability.pipeline import train_surrogate
    from stplan.stability.train import TrainConfig

    return train_surrogate(_cg_frame(make_frame), {"roll_model_hash": "synthetic"}, tiny_config,
                           TrainConfig(epochs=4, lr=3e-3, seed=1, patience=50), progress=False, alpha_failure=0.05)


def test_a_dataset_with_the_cg_column_trains_a_seven_feature_model_saved_as_format_4(cg_model, tmp_path):
    assert cg_model.scaling.names == FEATURES_CG and cg_model.config.n_features == 7
    path = save_model(cg_model, tmp_path / "m")
    meta = json.loads((path / "model.json").read_text())
    assert meta["format_version"] == 4 and meta["features"] == list(FEATURES_CG)
    assert meta["feature_ranges"]["payload_cg_m"]["unit"] == "m"
    loaded = load_model(path, check_hash=False)
    assert loaded.scaling.names == FEATURES_CG
    # a format tag that does not match the features is refused at load
    meta["format_version"] = 3
    (path / "model.json").write_text(json.dumps(meta))
    with pytest.raises(ArtefactError, match="format"):
        load_model(path, check_hash=False)


def test_the_boundary_hands_the_cg_to_a_model_that_takes_it_and_not_to_one_that_does_not(cg_model, tiny_model):
    from stplan.path import bspline_path

    paths = [bspline_path(10.0, 30.0, 3.75)] * RATIOS.size
    low = SurrogateBoundary(cg_model, payload_cg_m=1.4)
    high = SurrogateBoundary(cg_model, payload_cg_m=2.5)
    assert low.takes_cg and "payload CG 1.3" in low.training_ranges()
    a = low.evaluate(paths, RATIOS, 0.8, 25.0, 30_000.0)
    b = high.evaluate(paths, RATIOS, 0.8, 25.0, 30_000.0)
    # the CG reaches the network (a tiny model of 4 epochs: its outputs differ, whatever their quality)
    assert np.isfinite(a.failure_probability).all()
    assert np.abs(a.failure_probability - b.failure_probability).max() > 1e-5  # (float32 rounding: ~1e-8)
    assert low.judged["fallback"] == 0
    # the default rule's CG for that payload when none is given
    rule = SurrogateBoundary(cg_model)
    assert rule.cg_of(30_000.0) == pytest.approx(default_cg([30_000.0])[0])
    # a six-feature model knows only the default rule: another CG goes to the fallback, with the warning line
    six = SurrogateBoundary(tiny_model, payload_cg_m=1.6, fallback=make_boundary("unconstrained"))
    assert six.model.scaling.names == FEATURES and not six.takes_cg
    with pytest.warns(UserWarning, match="payload CG 1.6 m lie outside"):
        v = six.evaluate(paths, RATIOS, 0.8, 25.0, 30_000.0)
    assert six.judged["fallback"] == RATIOS.size and v.feasible.all()


def test_the_ramp_domain_excludes_the_corner_the_design_never_sampled(tiny_model):
    """A model whose design capped v^2 |kappa| answers inside the cap only; past it the fallback judges."""
    from stplan.path import bspline_path

    paths = [bspline_path(10.0, 30.0, 3.75)] * RATIOS.size
    b = SurrogateBoundary(tiny_model, fallback=make_boundary("unconstrained"))
    b.lateral_accel_max = 0.3  # as read from a design with that cap (model.json dataset.design)
    b.evaluate(paths, RATIOS, 0.8, 20.0, 30_000.0, road_curvature=1 / 1000)  # 0.4 m/s^2 > 0.3: outside
    assert b.judged["fallback"] == RATIOS.size
    b.evaluate(paths, RATIOS, 0.8, 15.0, 30_000.0, road_curvature=1 / 1000)  # 0.225 m/s^2: inside
    assert b.judged["surrogate"] == RATIOS.size


def test_scaling_names_follow_the_matrix_and_refuse_other_widths():
    X6 = np.column_stack([np.linspace(0.2, 1, 4), np.linspace(14, 30, 4), np.linspace(0, 4e4, 4), np.zeros(4),
                          np.ones(4), np.geomspace(100, 1e4, 4)])
    assert MinMaxScaling.fit(X6).names == FEATURES
    X7 = np.insert(X6, 3, np.linspace(1.3, 2.6, 4), axis=1)
    s7 = MinMaxScaling.fit(X7)
    assert s7.names == FEATURES_CG and s7.n_conditions == 5 and s7.w2_index == 6
    np.testing.assert_allclose(s7.inverse_transform(s7.transform(X7)), X7, rtol=1e-12)
    with pytest.raises(InputError, match="columns"):
        MinMaxScaling.fit(X7[:, :5])


def test_the_plan_level_conditions_of_a_cg_model_follow_its_design(cg_model, tiny_model):
    """Held-out plans for a seven-feature model draw its CG range, reach its smallest radius and keep to its
    ramp cap; each is planned and judged at its own CG."""
    import copy

    from stplan.stability.plan_level import model_conditions, plan_rows

    m = copy.copy(cg_model)
    m.meta = {**(cg_model.meta or {}), "dataset": {"design": {
        "payload_cg_range_m": [1.3, 2.6], "speed_range_kmh": [30.0, 110.0], "mu_range": [0.2, 1.0],
        "payload_range_t": [0.0, 40.0], "kappa_range": [-1 / 150, 1 / 150], "lateral_accel_max": 3.0}}}
    c = model_conditions(m, 300)
    assert c["payload_cg_m"].between(1.3, 2.6).all() and c["payload_cg_m"].std() > 0.3
    assert (c["speed"] ** 2 * c["road_curvature"].abs() <= 3.0 * (1 + 1e-9)).all() and c["speed"].min() < 35 / 3.6
    radii = 1.0 / c.loc[c["road_curvature"] != 0, "road_curvature"].abs()
    assert radii.min() < 170.0 and radii.max() > 1500.0
    assert "payload_cg_m" not in model_conditions(tiny_model, 20)  # a six-feature model: the default conditions
    rows, _ = plan_rows(m, c.head(2))
    assert len(rows) == 2 and rows["payload_cg_m"].tolist() == pytest.approx(c["payload_cg_m"].head(2).tolist())
