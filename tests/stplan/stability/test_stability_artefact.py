"""Saving and loading the surrogate: round trip, pickle-free load, corrupted and foreign files, hash check."""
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
    assert m.q == tiny_model.q and np.isfinite(m.q) and m.alpha == 0.01
    doc = json.loads((saved_model / "model.json").read_text())
    assert doc["architecture"]["n_encoder_layers"] == 1 and len(doc["scaling"]["lo"]) == 5
    for k in ("fit", "val", "calib", "test"):
        np.testing.assert_array_equal(m.splits[k], tiny_model.splits[k])
    # the recorded metrics are what the loaded model scores on the same data
    again = score_model(m, synth_df, m.splits)
    for split in ("train", "test", "heldout"):
        assert again[split]["rmse"] == pytest.approx(doc["metrics"][split]["rmse"], rel=1e-6)


def test_weights_load_without_pickle(saved_model):
    """model.pt is a plain state dict: torch's weights_only unpickler accepts it."""
    import torch

    state = torch.load(saved_model / "model.pt", weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())


def test_corrupted_weights_are_a_one_line_error(saved_model):
    p = saved_model / "model.pt"
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0xFF
    p.write_bytes(bytes(data))
    with pytest.raises(ArtefactError, match="corrupted") as exc:
        load_model(saved_model, check_hash=False)
    assert "\n" not in str(exc.value)


def test_weights_that_are_not_a_state_dict(saved_model):
    """A file with a valid checksum entry but arbitrary content (checksum removed) still fails cleanly."""
    doc = json.loads((saved_model / "model.json").read_text())
    del doc["weights_sha256"]
    (saved_model / "model.json").write_text(json.dumps(doc))
    (saved_model / "model.pt").write_bytes(b"not a torch file")
    with pytest.raises(ArtefactError, match="cannot be loaded"):
        load_model(saved_model, check_hash=False)


def test_pickled_object_is_refused(saved_model):
    """weights_only=True refuses arbitrary pickled objects (the reason the loader uses it)."""
    import torch

    doc = json.loads((saved_model / "model.json").read_text())
    del doc["weights_sha256"]
    (saved_model / "model.json").write_text(json.dumps(doc))
    torch.save({"x": np.random.default_rng(0)}, saved_model / "model.pt")  # needs the full unpickler
    with pytest.raises(ArtefactError):
        load_model(saved_model, check_hash=False)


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
