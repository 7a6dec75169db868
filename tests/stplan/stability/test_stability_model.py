"""Shapes, positional encoding, scaling, metrics, conformal maths and training of the surrogate."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from stplan.errors import InputError
from stplan.stability.conformal import conformal_quantile, failure_threshold
from stplan.stability.features import FEATURES, MinMaxScaling, feature_matrix
from stplan.stability.metrics import classification_metrics, conformal_metrics, regression_metrics, verdict_metrics
from stplan.stability.model import LTRTransformer, ModelConfig, sinusoidal_encoding
from stplan.stability.train import TrainConfig, make_splits, train_model, two_head_loss


def test_forward_shapes_and_layers():
    net = LTRTransformer(ModelConfig())
    out = net(torch.rand(7, 6))
    assert out.shape == (7, 2)  # (standardised LTR_max, failure logit)
    assert net.query.shape == (1, 2, 32)  # one decoder token per answer
    # torch.nn layers, four encoder layers, one decoder layer with masked self-attn and cross-attn
    assert isinstance(net.encoder, torch.nn.TransformerEncoder) and len(net.encoder.layers) == 4
    dec = net.decoder.layers[0]
    assert isinstance(dec.self_attn, torch.nn.MultiheadAttention) and isinstance(dec.multihead_attn, torch.nn.MultiheadAttention)
    assert net.encoder.layers[0].activation_relu_or_gelu == 1  # ReLU FFN (eq 24)
    with pytest.raises(ValueError):
        net(torch.rand(3, 5))


def test_each_feature_changes_the_output(tiny_config):
    torch.manual_seed(0)
    net = LTRTransformer(tiny_config).eval()
    x = torch.full((1, len(FEATURES)), 0.5)
    with torch.no_grad():
        base = net(x)[0]
    for j in range(len(FEATURES)):  # the road curvature (token 3) too
        x2 = x.clone()
        x2[0, j] = 0.9
        with torch.no_grad():
            out = net(x2)[0]
        for head in (0, 1):
            assert float(out[head]) != pytest.approx(float(base[head]), abs=1e-7), (FEATURES[j], head)


def test_regression_head_does_not_read_the_failure_token():
    """The decoder's causal mask: the LTR_max token (0) cannot attend to the failure token (1)."""
    torch.manual_seed(0)
    net = LTRTransformer(ModelConfig(d_model=16, n_heads=2, n_encoder_layers=1, dim_feedforward=32)).eval()
    x = torch.rand(4, 6)
    with torch.no_grad():
        before = net(x)
        net.query.data[0, 1] += 1.0  # change only the failure query
        after = net(x)
    torch.testing.assert_close(after[:, 0], before[:, 0])
    assert not torch.allclose(after[:, 1], before[:, 1])


def test_two_head_loss_regresses_only_rows_that_did_not_fail():
    out = torch.tensor([[0.0, 0.0], [5.0, 0.0]])
    y = torch.tensor([1.0, -100.0])  # the failed row's target is never looked at
    fail = torch.tensor([0.0, 1.0])
    total, mse, bce = two_head_loss(out, y, fail, failure_weight=2.0)
    assert float(mse) == pytest.approx(1.0)
    assert float(bce) == pytest.approx(math.log(2.0))
    assert float(total) == pytest.approx(1.0 + 2.0 * math.log(2.0))


def test_sinusoidal_encoding_matches_eq19():
    pe = sinusoidal_encoding(5, 8)
    for pos in range(5):
        for i in range(4):
            assert pe[pos, 2 * i] == pytest.approx(math.sin(pos / 10000 ** (2 * i / 8)), abs=1e-6)
            assert pe[pos, 2 * i + 1] == pytest.approx(math.cos(pos / 10000 ** (2 * i / 8)), abs=1e-6)
    # distinct positions
    assert torch.cdist(pe, pe).fill_diagonal_(1).min() > 0.1


def test_scaling_round_trip_and_constant_feature(make_frame):
    df = make_frame(100, 0)
    X = df[list(FEATURES)].to_numpy()
    for log_w2 in (True, False):
        s = MinMaxScaling.fit(X, log_w2=log_w2)
        Z = s.transform(X)
        assert Z.min() == pytest.approx(0.0) and Z[:, [0, 1, 2, 3, 5]].max(axis=0) == pytest.approx(1.0)
        assert np.all(Z[:, FEATURES.index("w1")] == 0.0)  # w1 is constant: mapped to 0, not NaN
        np.testing.assert_allclose(s.inverse_transform(Z), X, rtol=1e-12)
        assert MinMaxScaling.from_json(s.to_json()) == s
        assert s.in_domain(X).all()
        out = X[:2].copy()
        out[0, 0] = 1.5
        assert s.in_domain(out).tolist() == [False, True]
    with pytest.raises(InputError):
        MinMaxScaling.fit(X[:, :5])
    np.testing.assert_array_equal(feature_matrix(0.5, [10.0, 20.0], 0.0, 0.001, 1.0, 100.0)[:, 1], [10.0, 20.0])


def test_regression_metrics_known_values():
    m = regression_metrics([0.5, 1.0], [0.4, 1.1])
    assert m["mse"] == pytest.approx(0.01) and m["rmse"] == pytest.approx(0.1)
    assert m["mae"] == pytest.approx(0.1) and m["mape"] == pytest.approx(100 * (0.2 + 0.1) / 2)


def test_conformal_quantile_rank_and_small_n():
    y = np.arange(1, 200, dtype=float) / 1000  # 199 scores 0.001 ... 0.199
    q = conformal_quantile(y, np.zeros_like(y), alpha=0.01)
    assert q == pytest.approx(y[math.ceil(200 * 0.99) - 1])  # the 198th smallest
    assert conformal_quantile(y[:50], np.zeros(50), alpha=0.01) == math.inf  # n < 99: no finite bound


def test_conformal_coverage_on_synthetic_data():
    """Calibrated on one sample, the bound covers >= 99 % of many fresh samples (noise model known)."""
    rng = np.random.default_rng(3)
    f = lambda x: 0.3 + 0.4 * x  # noqa: E731 - a "model"
    coverages = []
    for _ in range(40):
        xc, xt = rng.uniform(0, 1, 400), rng.uniform(0, 1, 4000)
        yc = f(xc) + rng.normal(0, 0.05, xc.size) * (1 + xc)  # heteroscedastic noise
        yt = f(xt) + rng.normal(0, 0.05, xt.size) * (1 + xt)
        q = conformal_quantile(yc, f(xc), alpha=0.01)
        coverages.append(conformal_metrics(yt, f(xt) + q)["coverage"])
    # marginal guarantee: E[coverage] >= 0.99; the mean over 40 draws sits within noise of it
    assert np.mean(coverages) >= 0.985
    m = conformal_metrics([0.95, 0.5, 0.92], [0.85, 0.95, 0.95])
    assert m["false_safe_rate"] == pytest.approx(1 / 3) and m["missed_unsafe_rate"] == pytest.approx(0.5)
    assert m["false_unsafe_rate"] == pytest.approx(1 / 3)


def test_failure_threshold_rank_and_guarantee():
    p = np.linspace(0.01, 0.99, 199)  # scores of 199 failed calibration runs
    assert failure_threshold(p, alpha=0.01) == pytest.approx(p[1])  # k = floor(0.01 * 200) = 2
    assert failure_threshold(p[:50], alpha=0.01) == 0.0  # k = 0: no threshold above 0 is valid
    rng = np.random.default_rng(1)
    missed = []
    for _ in range(200):  # fresh failures miss the threshold at most alpha of the time (on average)
        t = failure_threshold(rng.beta(5, 1, 400), alpha=0.02)
        missed.append(np.mean(rng.beta(5, 1, 2000) < t))
    assert np.mean(missed) <= 0.02 + 0.004


def test_classification_and_verdict_metrics_known_values():
    m = classification_metrics([True, True, False, False], [0.9, 0.1, 0.6, 0.2], threshold=0.5)
    assert m["recall"] == 0.5 and m["precision"] == 0.5 and m["missed"] == 1 and m["false_alarm_rate"] == 0.5
    v = verdict_metrics([True, True, False, False], [True, False, False, True])
    assert v["false_safe"] == 1 and v["false_unsafe"] == 1 and v["agreement"] == 0.5


def test_splits_disjoint_and_seeded():
    s = make_splits(1472, TrainConfig(seed=4))
    idx = np.concatenate(list(s.values()))
    assert np.array_equal(np.sort(idx), np.arange(1472))
    assert s["test"].size == round(0.3 * 1472)
    assert all(np.array_equal(s[k], make_splits(1472, TrainConfig(seed=4))[k]) for k in s)
    assert not np.array_equal(s["test"], make_splits(1472, TrainConfig(seed=5))["test"])


def _short_training(make_frame, model_config, seed, epochs=4, lr=3e-3, batch_size=64):
    df = make_frame(300, 0, seed=2, n_calib=0)
    X, y, fail = df[list(FEATURES)].to_numpy(), df["ltr_max"].to_numpy(), df["failure"].to_numpy()
    return train_model(X[:250], y[:250], X[250:], y[250:], model_config,
                       TrainConfig(epochs=epochs, lr=lr, batch_size=batch_size, seed=seed, patience=100), progress=False,
                       fail_fit=fail[:250], fail_val=fail[250:])


def test_training_is_deterministic_with_a_seed(make_frame, tiny_config):
    state_before = torch.random.get_rng_state()
    a, b, c = (_short_training(make_frame, tiny_config, s) for s in (7, 7, 8))
    assert torch.equal(torch.random.get_rng_state(), state_before)  # the caller's RNG is untouched
    assert [h["train_loss"] for h in a.history] == [h["train_loss"] for h in b.history]
    for (k, va), vb in zip(a.net.state_dict().items(), b.net.state_dict().values()):
        assert torch.equal(va, vb), k
    assert a.history[-1]["train_loss"] != c.history[-1]["train_loss"]


@pytest.mark.parametrize("seed", [0, 1])
def test_short_real_training_learns_the_function(make_frame, seed):
    """The paper's architecture (4 encoder layers) learns a smooth function far below the constant predictor.

    A property with margin, not a knife edge: six epochs left the training loss anywhere from
    0.12 to 0.98 of the target variance depending on torch's CPU kernels (AVX-512 vs AVX2 vs
    the scalar fallback round differently, and early Adam steps amplify that). After 20
    epochs of the two-answer loss the best validation MSE was 0.015-0.059 of the variance and
    the last training loss 0.07-0.21 of the first, on all three kernels and seeds 0-2
    (measured), so the limits of 0.25 and 0.4 leave a factor of about 2-4.
    """
    r = _short_training(make_frame, ModelConfig(), seed, epochs=20, lr=1e-3, batch_size=16)
    df = make_frame(300, 0, seed=2, n_calib=0)
    y = df["ltr_max"].to_numpy()[250:][~df["failure"].to_numpy()[250:]]
    best_val = min(h["val_mse"] for h in r.history)
    assert best_val < 0.25 * np.var(y)
    assert r.history[-1]["train_loss"] < 0.4 * r.history[0]["train_loss"]
    assert r.best_epoch >= 2 and r.stopped_by == "epochs"


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0.2, 1.0), st.floats(13.0, 31.0), st.floats(0.0, 40_000.0), st.floats(-0.002, 0.002),
                          st.floats(10.0, 1e5)), min_size=2, max_size=30))
def test_scaling_property_round_trip_and_unit_box(rows):
    X = np.array([(mu, v, p, k, 1.0, w2) for mu, v, p, k, w2 in rows])
    s = MinMaxScaling.fit(X)
    Z = s.transform(X)
    assert np.all((Z >= -1e-12) & (Z <= 1 + 1e-12))
    np.testing.assert_allclose(s.inverse_transform(Z), X, rtol=1e-9, atol=1e-9)
    assert s.in_domain(X).all()


def test_conformal_quantile_is_monotone_in_alpha():
    rng = np.random.default_rng(0)
    y, f = rng.uniform(0, 1, 500), rng.uniform(0, 1, 500)
    qs = [conformal_quantile(y, f, a) for a in (0.2, 0.1, 0.05, 0.01)]
    assert qs == sorted(qs)

