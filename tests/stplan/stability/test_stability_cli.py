"""The ``stplan stability`` commands: train/evaluate round trip on a small table, one-line errors."""
from __future__ import annotations

import json

import pytest

from stplan.cli import main


def test_train_then_evaluate_json(small_dataset, tmp_path, capsys):
    out = tmp_path / "m"
    rc = main(["stability", "train", "--data", str(small_dataset), "--out", str(out), "--epochs", "2", "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    assert (out / "model.pt").is_file() and (out / "model.onnx").is_file() and (out / "ltr_dataset.parquet").is_file()
    capsys.readouterr()
    fig = tmp_path / "fig10.png"
    rc = main(["stability", "evaluate", "--model", str(out), "--json", "--no-physics", "--figure", str(fig),
               "--plan-conditions", "1", "--no-progress"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    rep = json.loads(cap.out)  # stdout holds the JSON alone
    for split in ("train", "test", "heldout"):
        for block in ("regression", "table3"):
            assert set(rep["sets"][split][block]) >= {"mse", "rmse", "mae", "mape"}
        assert set(rep["sets"][split]["failure"]) >= {"recall", "precision", "missed"}
        assert set(rep["sets"][split]["boundary"]) >= {"agreement", "false_safe_rate", "false_unsafe_rate"}
    assert rep["sets"]["heldout"]["conformal"]["coverage"] >= 0 and rep["q"] >= 0 and 0 <= rep["failure_threshold"] <= 1
    assert set(rep["baselines"]["gbm"]["sets"]["test"]["regression"]) >= {"mse", "rmse", "mae", "mape"}
    assert rep["timing"]["plan_ms"] > 0 and rep["timing"]["forward_ms"] > 0
    assert {"plan call [ms]", "off-grid failure recall", "verdict false-safe rate"} <= set(rep["goals"])
    assert all(g["met"] in (True, False, None) for g in rep["goals"].values())
    # per road curvature: every set by bucket, for the Transformer and the baseline on the same rows
    for model_rep in (rep, rep["baselines"]["gbm"]):
        buckets = model_rep["sets"]["heldout"]["by_curvature"]
        assert set(buckets) == {"straight", "inside", "outside", "curved"}
        assert buckets["inside"]["boundary"]["n"] + buckets["outside"]["boundary"]["n"] == buckets["curved"]["boundary"]["n"]
        assert buckets["straight"]["boundary"]["n"] + buckets["curved"]["boundary"]["n"] == model_rep["sets"]["heldout"]["boundary"]["n"]
    g = rep["goals"]["off-grid RMSE (no failure)"]
    assert g["by_curvature"]["curved"]["value"] == pytest.approx(rep["sets"]["heldout"]["by_curvature"]["curved"]["regression"]["rmse"])
    assert "by_curvature" not in rep["goals"]["plan call [ms]"] and rep["timing"]["boundary_curved_ms"] > 0
    assert fig.stat().st_size > 10_000
    # the plan-level section: both planners' plans driven in the roll model, the goal among the goals
    plan = rep["plan_level"]
    assert plan["conditions"] == 1 and "rows" not in plan and plan["checked"]["rejected"] == 0
    assert rep["goals"]["no chosen plan the roll model rejects"]["met"] is True
    # training recorded the metrics that evaluate recomputes
    doc = json.loads((out / "model.json").read_text())
    assert rep["sets"]["test"]["regression"]["rmse"] == pytest.approx(doc["metrics"]["sets"]["test"]["regression"]["rmse"], rel=1e-6)
    # the synthetic table claims another roll model: one warning line on stderr, evaluated anyway
    assert doc["roll_model_hash"] == "synthetic"
    warning_lines = [ln for ln in cap.err.splitlines() if ln.startswith("warning:")]
    assert len(warning_lines) == 1 and "another vehicle model" in warning_lines[0]


def test_text_report_has_the_curvature_table_and_goals_per_road(small_dataset, tmp_path, capsys):
    out = tmp_path / "m"
    assert main(["stability", "train", "--data", str(small_dataset), "--out", str(out), "--epochs", "1", "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["stability", "evaluate", "--model", str(out), "--no-physics", "--plan-conditions", "0"]) == 0
    text = capsys.readouterr().out
    assert "Per road curvature" in text and "outside" in text and "inside" in text
    goals = text[text.index("Goals"):]
    assert "straight" in goals.splitlines()[0] and "curved" in goals.splitlines()[0]


def test_dataset_without_road_curvature_is_refused_in_one_line(synth_df, tmp_path, capsys):
    from stplan.stability.dataset import write_dataset

    pq, _ = write_dataset(synth_df.drop(columns=["kappa_rel"]), {"roll_model_hash": "synthetic"}, tmp_path / "old.parquet")
    assert main(["stability", "train", "--data", str(pq), "--out", str(tmp_path / "m"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and err.count("\n") == 1 and "kappa_rel" in err and "stplan stability dataset" in err


@pytest.mark.parametrize(
    "args, needle",
    [
        (["stability", "train", "--data", "/nonexistent/d.parquet", "--out", "x"], "does not exist"),
        (["stability", "evaluate", "--model", "/nonexistent/model"], "no surrogate model"),
        (["stability", "dataset", "--out", "x.parquet", "--size", "4x4"], "4x4"),
        (["stability", "train", "--epochs", "0"], "epochs"),
    ],
)
def test_cli_errors_are_one_line(args, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = main(args)
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("error:") and err.count("\n") == 1 and needle in err


def test_corrupted_parquet_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(b"PAR1 nonsense")
    rc = main(["stability", "train", "--data", str(bad), "--out", str(tmp_path / "m")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error:") and "parquet" in err


def test_calibrate_sets_mondrian_offsets_and_keeps_the_network(make_frame, small_dataset, tmp_path, capsys):
    from stplan.stability.artefact import load_model
    from stplan.stability.dataset import write_dataset

    out = tmp_path / "m"
    assert main(["stability", "train", "--data", str(small_dataset), "--out", str(out), "--epochs", "1", "--no-progress"]) == 0
    before = json.loads((out / "model.json").read_text())
    extra = make_frame(n_grid=0, n_held=300, seed=11, n_calib=3000)
    new, _ = write_dataset(extra, {"kind": "stplan-ltr-dataset", "roll_model_hash": "synthetic", "design": {"seed": 11}},
                           tmp_path / "cal.parquet")
    capsys.readouterr()
    rc = main(["stability", "calibrate", "--model", str(out), "--data", str(new), "--out", str(tmp_path / "r"),
               "--bins", "0.7,0.8,0.85,0.9"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "recalibrated on" in cap.err and "per bin of f" in cap.err
    doc = json.loads((tmp_path / "r" / "model.json").read_text())
    bins = doc["conformal"]["bins"]
    assert len(bins["q"]) == len(bins["edges"]) + 1 and all(q >= doc["conformal"]["q"] for q in bins["q"])
    assert doc["onnx_sha256"] == before["onnx_sha256"]  # the same network
    assert doc["recalibration"]["before"]["q"] == before["conformal"]["q"]
    data = json.loads((tmp_path / "r" / "ltr_dataset.json").read_text())
    left_out = data["offgrid_rows_left_out"]  # the synthetic draw reaches a little past the pool's ranges
    assert 0 < left_out < 150 and f"{left_out} of the dataset's 3300 off-grid rows" in cap.err
    assert 2850 < doc["conformal"]["n_calib"] + doc["failure"]["n_calib"] <= 3000
    model = load_model(tmp_path / "r", check_hash=False)
    assert model.q_bins == tuple(bins["q"])
    # the pool is the training one (the splits still index it), the off-grid rows are the new ones
    assert main(["stability", "evaluate", "--model", str(tmp_path / "r"), "--json", "--no-baselines",
                 "--plan-conditions", "0"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["sets"]["test"]["regression"]["rmse"] == pytest.approx(before["metrics"]["sets"]["test"]["regression"]["rmse"])
    assert 280 < rep["sets"]["heldout"]["boundary"]["n"] <= 300 and rep["q_bins"] == bins["q"]
    assert len(rep["sets"]["heldout"]["coverage_by_bin"]) == len(bins["edges"]) + 1
    assert "off-grid coverage, worst bin f >= 0.7" in rep["goals"]

