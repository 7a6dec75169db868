"""Synthetic LTR-like data for the surrogate tests: a smooth known function of the six features.

Runs whose uncapped value reaches 1, and sharp paths on slippery roads, are "failures" (as a
rollover or a lost path is in the roll model): their target is 1 and ``failure`` is set, the
dataset's convention. The road curvature acts as it does on a truck: a change to the outside
of a curve (kappa_rel < 0) transfers more load than one on the straight road, a change to the
inside less.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from stplan.stability.model import ModelConfig

TINY = ModelConfig(d_model=16, n_heads=2, n_encoder_layers=1, n_decoder_layers=1, dim_feedforward=32)
KAPPA = 1 / 500  # the surrogate's curvature domain [1/m]


def synthetic_raw(X: np.ndarray) -> np.ndarray:
    """Rises with speed^2 and payload, falls with log10(w2), saturates with friction, rises to the outside (uncapped)."""
    mu, v, p, k, _, w2 = X.T
    ay = (v / 30.0) ** 2 * (1.2 - 0.2 * np.log10(w2)) - 0.6 * v**2 * k / 9.81
    return 0.15 + 0.8 * ay * (0.6 + p / 40_000.0) * np.minimum(1.0, mu / 0.5)


def synthetic_ltr(X: np.ndarray) -> np.ndarray:
    """The target: the raw value capped at 1."""
    return np.minimum(1.0, synthetic_raw(X))


def synthetic_failure(X: np.ndarray) -> np.ndarray:
    """Failure: the raw value reaches 1, or a sharp path (w2 < 1000) on a slippery road (mu < 0.35)."""
    return (synthetic_raw(X) >= 1.0) | ((X[:, 0] < 0.35) & (X[:, 5] < 1000.0))


def synthetic_kappa(rng: np.random.Generator, n: int) -> np.ndarray:
    """kappa_rel as the dataset draws it: a quarter on the straight road, the rest uniform in +-1/500 1/m."""
    return np.where(rng.uniform(size=n) < 0.25, 0.0, rng.uniform(-KAPPA, KAPPA, n))


def synthetic_frame(n_grid: int = 800, n_held: int = 150, seed: int = 0, n_calib: int = 250) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for design, n in (("grid", n_grid), ("heldout", n_held), ("calib", n_calib)):
        X = np.column_stack([rng.uniform(0.2, 1.0, n), rng.uniform(50 / 3.6, 110 / 3.6, n), rng.uniform(0, 40_000, n),
                             synthetic_kappa(rng, n), np.ones(n), 10 ** rng.uniform(2, 4, n)])
        d = pd.DataFrame(X, columns=["mu", "speed", "payload_kg", "kappa_rel", "w1", "w2"])
        d["road_curvature"] = d["kappa_rel"]  # the dataset's paths change left
        d["ltr_max"] = synthetic_ltr(X)
        d["failure"] = synthetic_failure(X)
        d.loc[d["failure"], "ltr_max"] = 1.0
        d["design"] = design
        rows.append(d)
    return pd.concat(rows, ignore_index=True)


@pytest.fixture(scope="session")
def synth_df() -> pd.DataFrame:
    return synthetic_frame()


@pytest.fixture(scope="session")
def tiny_model(synth_df):
    """A tiny surrogate trained for a few epochs (session-wide: training is the slow part)."""
    from stplan.stability.pipeline import train_surrogate
    from stplan.stability.train import TrainConfig

    return train_surrogate(synth_df, {"roll_model_hash": "synthetic"}, TINY,
                           TrainConfig(epochs=6, lr=3e-3, seed=1, patience=50), progress=False, alpha_failure=0.05)


@pytest.fixture()
def saved_model(tiny_model, tmp_path):
    from stplan.stability.artefact import save_model

    return save_model(tiny_model, tmp_path / "model")


@pytest.fixture(scope="session")
def make_frame():
    """The synthetic-table factory (conftest modules cannot be imported under --import-mode=importlib)."""
    return synthetic_frame


@pytest.fixture(scope="session")
def tiny_config():
    return TINY


@pytest.fixture()
def small_dataset(synth_df, tmp_path):
    """The synthetic table as a dataset file (its roll-model hash "synthetic")."""
    from stplan.stability.dataset import write_dataset

    pq, _ = write_dataset(synth_df, {"kind": "stplan-ltr-dataset", "roll_model_hash": "synthetic"}, tmp_path / "d.parquet")
    return pq
