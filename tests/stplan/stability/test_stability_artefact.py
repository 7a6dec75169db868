"""Saving and loading the surrogate: round trip, pickle-free load, corrupted and foreign files, hash check, no torch."""
from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from stplan.errors import ArtefactError
from stplan.stability.artefact import RollModelMismatchWarning, load_model
from stplan.stability.pipeline import features_of, score_model


def test_round_trip_reproduces_predictions_and_metrics(tiny_model, saved_model, synth_df):
    m = load_model(saved_model, check_hash=False)
    X = features_of(synth_df)
    np.testing.assert_array_equal(m.predict(X), tiny_model.predict(X))
    np.testing.assert_array_equal(m.failure_probability(X), tiny_model.failure_probability(X))
    assert m.q == tiny_model.q and np.isfinite(m.q) and m.alpha == 0.01
    assert m.failure_threshold == tiny_model.failure_threshold and 0.0 <= m.failure_threshold <= 1.0
    doc = json.loads((saved_model / "model.json").read_text())
    assert doc["architecture"]["n_encoder_layers"] == 1 and doc["architecture"]["n_features"] == 6
    assert doc["format_version"] == 3 and len(doc["scaling"]["lo"]) == 6
    # model.json records the feature list and the training ranges (SI units, w2 off its log axis)
    assert doc["features"] == ["mu", "speed", "payload_kg", "kappa_rel", "w1", "w2"]
    ranges = doc["feature_ranges"]
    assert ranges["kappa_rel"]["unit"] == "1/m" and -0.002 <= ranges["kappa_rel"]["lo"] < 0 < ranges["kappa_rel"]["hi"] <= 0.002
    assert 100 <= ranges["w2"]["lo"] < ranges["w2"]["hi"] <= 10_000
    for k in ("fit", "val", "calib", "test"):
        np.testing.assert_array_equal(m.splits[k], tiny_model.splits[k])
    # the recorded metrics are what the loaded model scores on the same data
    again = score_model(m, synth_df, m.splits)
    for split in ("train", "test", "heldout"):
        for block in ("regression", "table3"):
            got, rec = again["sets"][split][block]["rmse"], doc["metrics"]["sets"][split][block]["rmse"]
            assert got == pytest.approx(rec, rel=1e-6), (split, block)
        assert again["sets"][split]["failure"] == doc["metrics"]["sets"][split]["failure"]


def test_onnx_graph_gives_the_torch_outputs(tiny_model, synth_df):
    """The exported graph the planner runs computes what the torch module computes (float32 rounding), six inputs."""
    import torch

    X = features_of(synth_df)
    assert X.shape[1] == 6 and (X[:, 3] > 0).any() and (X[:, 3] < 0).any() and (X[:, 3] == 0).any()  # curves both ways
    assert tiny_model.session(None).get_inputs()[0].shape == ["n", 6]
    assert tiny_model.session(23).get_inputs()[0].shape == [23, 6]
    Xn = tiny_model.scaling.transform(X)
    with torch.no_grad():
        ref = tiny_model.net(torch.as_tensor(Xn, dtype=torch.float32)).double().numpy()
    f, p = tiny_model.outputs(X)
    np.testing.assert_allclose(f, ref[:, 0] * tiny_model.y_std + tiny_model.y_mean, atol=1e-5)
    np.testing.assert_allclose(p, 1 / (1 + np.exp(-ref[:, 1])), atol=1e-5)
    # the fixed-batch session of the planner gives the free one's numbers
    f23, p23 = tiny_model.raw(Xn[:23], batch=23)
    np.testing.assert_allclose(f23, f[:23], atol=1e-6)
    np.testing.assert_allclose(p23, p[:23], atol=1e-6)


def test_loading_and_planning_do_not_import_torch(saved_model):
    """The planner runs the ONNX graph: loading the surrogate and planning leave torch unimported."""
    import subprocess
    import sys

    code = ("import sys, warnings; warnings.simplefilter('ignore');"
            "from stplan.stability import SurrogateBoundary; from stplan.planner import Planner;"
            f"b = SurrogateBoundary({str(saved_model)!r});"
            "p = Planner(boundary=b).plan(0.6, 25.0, 20000.0);"
            "print(len(p.candidates), 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    n, torch_loaded = out.stdout.split()
    assert int(n) > 0 and torch_loaded == "False"


def test_weights_load_without_pickle(saved_model):
    """model.pt is a plain state dict: torch's weights_only unpickler accepts it."""
    import torch

    state = torch.load(saved_model / "model.pt", weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())


@pytest.mark.parametrize("name", ["model.onnx", "model.pt"])
def test_corrupted_files_are_a_one_line_error(saved_model, name):
    p = saved_model / name
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0xFF
    p.write_bytes(bytes(data))
    with pytest.raises(ArtefactError, match="corrupted") as exc:
        load_model(saved_model, check_hash=False).net  # model.pt is read when the torch module is asked for
    assert "\n" not in str(exc.value)


def test_onnx_that_is_not_a_graph(saved_model):
    """A file with a matching checksum but no ONNX graph fails at load, in one line."""
    import hashlib

    (saved_model / "model.onnx").write_bytes(b"not an onnx graph")
    doc = json.loads((saved_model / "model.json").read_text())
    doc["onnx_sha256"] = hashlib.sha256(b"not an onnx graph").hexdigest()
    (saved_model / "model.json").write_text(json.dumps(doc))
    with pytest.raises(ArtefactError, match="cannot be run") as exc:
        load_model(saved_model, check_hash=False)
    assert "\n" not in str(exc.value)


def test_weights_that_are_not_a_state_dict(saved_model):
    """A file with a valid checksum entry but arbitrary content (checksum removed) still fails cleanly."""
    doc = json.loads((saved_model / "model.json").read_text())
    del doc["weights_sha256"]
    (saved_model / "model.json").write_text(json.dumps(doc))
    (saved_model / "model.pt").write_bytes(b"not a torch file")
    with pytest.raises(ArtefactError, match="cannot be loaded"):
        load_model(saved_model, check_hash=False).net


def test_pickled_object_is_refused(saved_model):
    """weights_only=True refuses arbitrary pickled objects (the reason the loader uses it)."""
    import torch

    doc = json.loads((saved_model / "model.json").read_text())
    del doc["weights_sha256"]
    (saved_model / "model.json").write_text(json.dumps(doc))
    torch.save({"x": np.random.default_rng(0)}, saved_model / "model.pt")  # needs the full unpickler
    with pytest.raises(ArtefactError):
        load_model(saved_model, check_hash=False).net


@pytest.mark.parametrize("content", ["{not json", json.dumps({"name": "some other model"}), json.dumps([1, 2])])
def test_foreign_or_broken_json(saved_model, content):
    (saved_model / "model.json").write_text(content)
    with pytest.raises(ArtefactError) as exc:
        load_model(saved_model)
    assert "\n" not in str(exc.value)


def test_incomplete_json(saved_model):
    doc = json.loads((saved_model / "model.json").read_text())
    del doc["scaling"]
    (saved_model / "model.json").write_text(json.dumps(doc))
    with pytest.raises(ArtefactError, match="incomplete"):
        load_model(saved_model)


def test_missing_directory(tmp_path):
    with pytest.raises(ArtefactError, match="no surrogate model"):
        load_model(tmp_path / "nothing")


def test_roll_model_hash_mismatch_warns(saved_model):
    with pytest.warns(RollModelMismatchWarning, match="another vehicle model"):
        load_model(saved_model, expected_hash="0" * 64)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_model(saved_model, expected_hash="synthetic")  # the recorded one: silent


def test_format_2_model_is_refused_in_one_line(saved_model):
    """A surrogate of the five-feature format (no road curvature) is not guessed at: retrain."""
    doc = json.loads((saved_model / "model.json").read_text())
    doc["format_version"] = 2
    (saved_model / "model.json").write_text(json.dumps(doc))
    with pytest.raises(ArtefactError) as exc:
        load_model(saved_model, check_hash=False)
    msg = str(exc.value)
    assert "\n" not in msg and "format version 2 (five features, no road-curvature input)" in msg
    assert "reads 3" in msg and "stplan stability dataset" in msg and "stplan stability train" in msg


def test_format_2_model_evaluate_exits_2_in_one_line(saved_model, capsys):
    from stplan.cli import main

    doc = json.loads((saved_model / "model.json").read_text())
    doc["format_version"] = 2
    (saved_model / "model.json").write_text(json.dumps(doc))
    assert main(["stability", "evaluate", "--model", str(saved_model), "--no-baselines"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and err.count("\n") == 1 and "format version 2" in err
