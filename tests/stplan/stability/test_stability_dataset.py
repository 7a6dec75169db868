"""The LTR dataset from the real roll model (a few runs) and its design."""
from __future__ import annotations

import json

import numpy as np
import pytest

from stplan.cli import main
from stplan.stability.dataset import DatasetDesign, design_table, generate_dataset, read_dataset


@pytest.fixture(scope="module")
def small_cluster(tmp_path_factory):
    from stplan.cluster import build_cluster, save_cluster

    c = build_cluster(ratios=[1_000.0, 10_000.0], n_particles=12, n_iter=25)  # trackable paths (ratio 100 is not)
    return save_cluster(c, tmp_path_factory.mktemp("cluster") / "c")


def test_design_has_paper_size_and_off_grid_sets():
    ratios = np.geomspace(100, 10_000, 23)
    df = design_table(ratios)
    grid = df[df.design == "grid"]
    # the paper's 1472-run grid on the straight road and on the shipped alignments' curves, both ways
    assert len(grid) == 5 * 1472 == 5 * 4 * 4 * 4 * 23
    assert sorted(grid.kappa_rel.unique()) == pytest.approx([-1 / 600, -1 / 800, 0.0, 1 / 800, 1 / 600], abs=1e-15)
    assert grid.groupby("kappa_rel").size().eq(1472).all()
    straight = grid[grid.kappa_rel == 0]
    assert sorted(np.round(straight.mu.unique(), 6)) == pytest.approx([0.2, 0.466667, 0.733333, 1.0], abs=1e-6)
    assert straight.speed_kmh.min() == pytest.approx(50) and straight.speed_kmh.max() == pytest.approx(110)
    assert straight.payload_kg.max() == pytest.approx(40_000)
    for name, n in (("heldout", 2000), ("calib", 2000), ("train", 4416)):
        d = df[df.design == name]
        assert len(d) == n and d.mu.between(0.2, 1.0).all() and d.payload_kg.between(0, 40_000).all()
        # off the grid: no held-out condition coincides with a grid node
        assert not np.isin(np.round(d.mu, 9), np.round(grid.mu.unique(), 9)).any()
        # Latin hypercube: one sample per stratum in each dimension
        assert np.bincount((((d.mu - 0.2) / 0.8) * len(d)).astype(int).clip(0, len(d) - 1), minlength=len(d)).max() == 1
        # the curvature: a quarter on the straight road, the rest continuous over +-1/500 1/m, both ways evenly
        k = d.kappa_rel.to_numpy()
        assert np.mean(k == 0) == pytest.approx(0.25, abs=1 / n) and np.abs(k).max() <= 1 / 500
        curved = k[k != 0]
        assert np.unique(curved).size == curved.size and abs(np.mean(curved > 0) - 0.5) < 0.01
        assert np.abs(curved).max() > 0.99 / 500 and np.abs(curved).min() < 0.01 / 500  # the whole range is reached
    held, cal, train = df[df.design == "heldout"], df[df.design == "calib"], df[df.design == "train"]
    assert not np.isin(held.mu.to_numpy(), cal.mu.to_numpy()).any()  # independent draws
    assert not np.isin(train.mu.to_numpy(), np.r_[held.mu.to_numpy(), cal.mu.to_numpy()]).any()
    # verdict design: 200 off-grid conditions, each with every ratio, as the planner asks
    v = df[df.design == "verdict"]
    assert len(v) == 200 * 23 and v.groupby("condition").ratio_index.nunique().eq(23).all()
    assert v.groupby("condition")[["mu", "speed", "payload_kg", "kappa_rel"]].nunique().eq(1).all().all()
    assert (v.groupby("condition").kappa_rel.first() == 0).mean() == pytest.approx(0.25, abs=0.01)
    assert (df.loc[df.design != "verdict", "condition"] == -1).all()
    np.testing.assert_array_equal(df.w2, ratios[df.ratio_index])
    assert (df.w1 == 1).all() and df.sample_id.is_unique


@pytest.mark.parametrize("change", [{"kappa_range": (-0.01, 0.01)}, {"grid_kappa": (1 / 100,)}, {"grid_kappa": ()},
                                    {"straight_share": 1.5}])
def test_design_curvatures_outside_the_domain_are_refused(change):
    """Beyond radius 150 m (the ramp domain), no curvature at all, or a share outside [0, 1]."""
    from dataclasses import replace

    from stplan.errors import InputError
    from stplan.stability.dataset import DEFAULT_DESIGN

    with pytest.raises(InputError):
        design_table(np.geomspace(100, 10_000, 3), replace(DEFAULT_DESIGN, **change))


def test_real_runs_follow_physical_expectations(small_cluster):
    from stplan.cluster import load_cluster
    from stplan.vehicle import MODEL_HASH, simulate_lane_changes

    design = DatasetDesign(mu_range=(1.0, 1.0), speed_range_kmh=(50, 70), payload_range_t=(20, 20), grid=(1, 2, 1),
                           grid_kappa=(0.0, 1 / 600, -1 / 600), n_heldout=2, n_calib=0, n_train=0, n_verdict=0)
    cluster = load_cluster(small_cluster)
    df, meta = generate_dataset(cluster, design, progress=False)
    assert len(df) == 3 * 4 + 2 and meta["roll_model_hash"] == MODEL_HASH and meta["n_grid"] == 12
    ok = df[~df.failed]
    # target = largest of tractor, trailer and whole-vehicle LTR
    np.testing.assert_allclose(ok.ltr_max, ok[["ltr_tractor", "ltr_trailer", "ltr_total"]].max(axis=1).clip(upper=1), atol=1e-12)
    assert (df.loc[df.failed, "ltr_max"] == 1.0).all() and df.ltr_max.between(0, 1).all()
    g = df[df.design == "grid"].set_index(["kappa_rel", "ratio_index", "speed_kmh"]).ltr_max
    for r in (0, 1):  # faster -> more load transfer on the same path
        assert g.loc[(0.0, r, 70.0)] > g.loc[(0.0, r, 50.0)]
    for k in (1 / 600, -1 / 600):  # on the long, gentle path the steady cornering adds to the change's load, both ways
        for v in (50.0, 70.0):
            assert g.loc[(k, 1, v)] > g.loc[(0.0, 1, v)] + 0.05
    assert g.loc[(0.0, 0, 70.0)] >= g.loc[(0.0, 1, 70.0)]  # the short, sharp path (small w2) transfers more load
    # the cluster's paths change left, so the road curvature simulated is kappa_rel; a right change on the
    # mirrored road is the same run (the roll model's mirror symmetry that makes one signed feature enough)
    np.testing.assert_array_equal(df.road_curvature, df.kappa_rel)
    row = df[(df.design == "grid") & (df.kappa_rel < 0) & (df.speed_kmh == 70.0)].iloc[0]
    right = simulate_lane_changes([cluster.path(int(row.ratio_index), lateral_offset=-cluster.lateral_offset)], row.speed,
                                  row.mu, row.payload_kg, keep_series=False, road_curvature=-row.kappa_rel)
    assert right.ltr_max[0] == pytest.approx(row.ltr_max, abs=1e-9)
    k = df.kappa_rel
    assert meta["road_curvature"]["rows"] == {"inside": int((k > 0).sum()), "outside": int((k < 0).sum()),
                                              "straight": int((k == 0).sum())}
    assert (df.unsafe == (df.ltr_max >= 0.9)).all()
    assert (df.failure == (df.failed | df.wheel_lift)).all()
    assert meta["timing"]["simulation_seconds"] > 0 and meta["status_counts"]


def test_dataset_cli_writes_parquet_and_metadata(small_cluster, tmp_path, capsys):
    out = tmp_path / "ds.parquet"
    rc = main(["stability", "dataset", "--out", str(out), "--size", "1x1x1", "--heldout", "2", "--calib", "1",
               "--train", "1", "--verdict", "1", "--cluster", str(small_cluster), "--no-progress"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert cap.out.strip() == str(out)
    df, meta = read_dataset(out)
    assert len(df) == 5 * 2 + 2 + 1 + 1 + 2 and set(df.design) == {"grid", "heldout", "calib", "train", "verdict"}
    assert json.loads(out.with_suffix(".json").read_text())["design"]["grid"] == [1, 1, 1]
    assert {"ltr_max", "wheel_lift", "max_cross_track", "status", "failed", "failure", "unsafe", "ltr_bound_by",
            "condition", "kappa_rel", "road_curvature"} <= set(df.columns)
    assert sorted(df[df.design == "grid"].kappa_rel) == pytest.approx(sorted([0, 1 / 800, -1 / 800, 1 / 600, -1 / 600] * 2))
    assert meta["design"]["straight_share"] == 0.25 and meta["road_curvature"]["grid_levels"][0] == 0.0


def test_dataset_cli_straight_share(small_cluster, tmp_path, capsys):
    """--straight-share 1 puts every off-grid run on the straight road (the grid keeps its curves)."""
    out = tmp_path / "ds.parquet"
    rc = main(["stability", "dataset", "--out", str(out), "--size", "1x1x1", "--heldout", "3", "--calib", "0",
               "--train", "2", "--verdict", "0", "--straight-share", "1", "--cluster", str(small_cluster), "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    df, meta = read_dataset(out)
    assert (df[df.design != "grid"].kappa_rel == 0).all() and (df[df.design == "grid"].kappa_rel != 0).sum() == 8
    assert meta["design"]["straight_share"] == 1.0
