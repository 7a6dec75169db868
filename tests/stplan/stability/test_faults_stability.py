"""Fault injection for the surrogate artefact and the stability commands (issue 10; docs/faults.md).

Damaged model.json values are refused on load with one line naming the file (q = -1 made
every candidate feasible); train and dataset never replace what is not their own output and
replace their own only with --overwrite.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from stplan.cli import main
from stplan.errors import ArtefactError
from stplan.stability.artefact import load_model


def _edit(model_dir: Path, change) -> None:
    doc = json.loads((model_dir / "model.json").read_text())
    change(doc)
    (model_dir / "model.json").write_text(json.dumps(doc))


DAMAGE = {
    "q negative": (lambda d: d["conformal"].update(q=-1.0), "conformal.q = -1.0 is negative"),
    "q missing (inf)": (lambda d: d["conformal"].update(q=None), "conformal.q = inf is not a finite number"),
    "alpha": (lambda d: d["conformal"].update(alpha=2.0), "conformal.alpha = 2.0"),
    "threshold": (lambda d: d.update(threshold=5.0), "threshold = 5.0"),
    "target spread": (lambda d: d["target_scaling"].update(std=0.0), "positive std"),
    "feature names": (lambda d: d["scaling"].update(names=["mu", "v", "payload_kg", "kappa_rel", "w1", "w2"]),
                      "feature names"),
    "five features": (lambda d: d["scaling"].update(names=["mu", "speed", "payload_kg", "w1", "w2"]), "feature names"),
    "scaling order": (lambda d: d["scaling"].update(lo=[1.0, 13.9, 0.0, -0.002, 1.0, 2.0],
                                                    hi=[0.2, 30.6, 40000.0, 0.002, 1.0, 5.0]), "lo <= hi"),
    "scaling physical": (lambda d: d["scaling"]["hi"].__setitem__(0, 5.0), "outside the physical range"),
    "curvature beyond the domain": (lambda d: d["scaling"]["hi"].__setitem__(3, 0.01), "scaling range of kappa_rel"),
}


@pytest.mark.parametrize("name", list(DAMAGE))
def test_damaged_model_json_is_refused_on_load(saved_model, name):
    change, needle = DAMAGE[name]
    _edit(saved_model, change)
    with pytest.raises(ArtefactError, match="model.json") as info:
        load_model(saved_model, check_hash=False)
    assert needle in str(info.value)


def test_q_negative_evaluate_exits_2_in_one_line(one_error, saved_model, capsys):
    _edit(saved_model, lambda d: d["conformal"].update(q=-1.0))
    assert main(["stability", "evaluate", "--model", str(saved_model), "--no-baselines"]) == 2
    msg = one_error()
    assert str(saved_model / "model.json") in msg and "conformal.q = -1.0 is negative" in msg


@pytest.fixture()
def dataset(synth_df, tmp_path):
    from stplan.stability.dataset import write_dataset

    pq, _ = write_dataset(synth_df, {"roll_model_hash": "synthetic"}, tmp_path / "data" / "d.parquet")
    return pq


def test_train_refuses_a_folder_with_other_files(file_tree, one_error, dataset, tmp_path, capsys):
    out = tmp_path / "m"
    out.mkdir()
    (out / "results.csv").write_text("keep")
    assert main(["stability", "train", "--data", str(dataset), "--out", str(out), "--epochs", "1", "--no-progress"]) == 2
    assert "is not empty and is not the output of an stplan command" in one_error()
    assert file_tree(out) == {"results.csv": b"keep"}


def test_train_replaces_its_own_model_only_with_overwrite(file_tree, one_error, dataset, saved_model, capsys):
    before = file_tree(saved_model)
    args = ["stability", "train", "--data", str(dataset), "--out", str(saved_model), "--epochs", "1", "--no-progress"]
    assert main(args) == 2
    assert "pass --overwrite to replace it" in one_error()
    assert file_tree(saved_model) == before
    assert main(args + ["--overwrite"]) == 0
    assert file_tree(saved_model) != before and load_model(saved_model, check_hash=False).q >= 0


def test_train_refuses_an_out_holding_its_data(file_tree, one_error, dataset, capsys):
    before = file_tree(dataset.parent)
    assert main(["stability", "train", "--data", str(dataset), "--out", str(dataset.parent), "--overwrite",
                 "--no-progress"]) == 2
    assert "holds an input of this command" in one_error()
    assert file_tree(dataset.parent) == before


def test_dataset_never_overwrites_a_foreign_file_and_its_own_only_with_overwrite(one_error, dataset, tmp_path, capsys):
    foreign = tmp_path / "other.parquet"
    foreign.write_bytes(b"someone else's table")
    args = ["stability", "dataset", "--size", "1x1x1", "--heldout", "1", "--calib", "1", "--no-progress"]
    assert main(args + ["--out", str(foreign), "--overwrite"]) == 2
    assert "is not an output of this command" in one_error()
    assert foreign.read_bytes() == b"someone else's table"
    before = dataset.read_bytes()
    assert main(args + ["--out", str(dataset)]) == 2
    assert "pass --overwrite to replace it" in one_error()
    assert dataset.read_bytes() == before


def test_dataset_on_a_read_only_file_system_fails_before_simulating(one_error, read_only_dir, capsys, monkeypatch):
    fs = read_only_dir
    import stplan.stability.dataset as ds

    def never(*args, **kwargs):  # the check comes first: nothing is simulated
        raise AssertionError("simulated before checking the output")

    monkeypatch.setattr(ds, "generate_dataset", never)
    assert main(["stability", "dataset", "--out", str(fs / "d.parquet"), "--no-progress"]) == 2
    assert "read-only file system" in one_error().lower()


def test_shipped_model_passes_the_checks():
    m = load_model(check_hash=False)
    assert 0 <= m.q < 0.5 and m.threshold == 0.9  # the artefact every run uses by default


def test_calibrate_refuses_another_roll_model_and_no_calib_rows(make_frame, small_dataset, tmp_path, capsys):
    from stplan.stability.dataset import write_dataset

    out = tmp_path / "m"
    assert main(["stability", "train", "--data", str(small_dataset), "--out", str(out), "--epochs", "1", "--no-progress"]) == 0
    other, _ = write_dataset(make_frame(n_grid=0, n_calib=300, seed=4), {"roll_model_hash": "another"}, tmp_path / "o")
    no_cal, _ = write_dataset(make_frame(n_grid=0, n_calib=0, seed=4), {"roll_model_hash": "synthetic"}, tmp_path / "n")
    for data, needle in ((other, "would mix two vehicles"), (no_cal, "no calibration rows")):
        capsys.readouterr()
        rc = main(["stability", "calibrate", "--model", str(out), "--data", str(data), "--out", str(tmp_path / "r")])
        err = [ln for ln in capsys.readouterr().err.splitlines() if not ln.startswith("warning:")]  # the synthetic hash
        assert rc == 2 and len(err) == 1 and err[0].startswith("error:") and needle in err[0], err
        assert not (tmp_path / "r").exists()


def test_calibrate_without_bins_keeps_one_offset_and_bad_bins_are_one_line(make_frame, small_dataset, tmp_path, capsys):
    from stplan.stability.dataset import write_dataset

    out = tmp_path / "m"
    assert main(["stability", "train", "--data", str(small_dataset), "--out", str(out), "--epochs", "1", "--no-progress"]) == 0
    new, _ = write_dataset(make_frame(n_grid=0, n_held=100, seed=12, n_calib=1000), {"roll_model_hash": "synthetic"},
                           tmp_path / "c")
    assert main(["stability", "calibrate", "--model", str(out), "--data", str(new), "--out", str(tmp_path / "r")]) == 0
    doc = json.loads((tmp_path / "r" / "model.json").read_text())
    assert "bins" not in doc["conformal"] and doc["recalibration"]["command"] == "stplan stability calibrate"
    capsys.readouterr()
    rc = main(["stability", "calibrate", "--model", str(out), "--data", str(new), "--out", str(tmp_path / "b"),
               "--bins", "0.9,0.8"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "increasing edges" in err and len(err.splitlines()) == 1 and not (tmp_path / "b").exists()
