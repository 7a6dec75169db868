"""Training of the LTR_max Transformer: splits, schedule, early stopping.

Splits (from one seeded permutation of the training pool: the grid and train designs' rows):

* test  = 30 % of the pool (the paper's 7:3 split);
* the 70 % training part is cut again into ``fit`` (the rows the optimiser sees, 90 %
  of the part) and ``val`` (10 %, early stopping and the choice of the best epoch).
* calibration rows for the conformal quantile: the dataset's own ``calib`` design (a
  separate off-grid Latin hypercube, see :mod:`stplan.stability.dataset`). Only when a
  dataset has none, ``calib_fraction`` of the training part is held back from the grid
  instead. Why off-grid: the planner queries continuous conditions, and split conformal
  covers only queries exchangeable with the calibration rows. Calibrated on grid nodes
  (rows whose mu, speed and payload all occur in training, with other ratios), q came
  out at 0.017 and covered only 80 % of the off-grid set (first dataset of the roll
  model, 930 epochs); the grid test split is an interpolation-free test.

Reported "train" metrics are on ``fit``.

Schedule (paper section 4.2): up to 5000 epochs, piecewise learning rate halved every
80 epochs. The paper starts at 0.01; here the default start is 1e-3 because 0.01 is
unstable for this post-norm Transformer with Adam: on the synthetic test function
(tests/stplan/stability/conftest.py, 1 030 rows) lr 0.01 collapsed to the constant
predictor within 10 epochs (train MSE stuck at the target variance 0.0101 for 100
epochs, test RMSE 0.108), while lr 1e-3 reached test RMSE 0.010 in 60 epochs; a
pre-norm stack survives 0.01 but ends at twice the error of 1e-3 (0.018 vs 0.009). On
the shipped LTR dataset lr 0.01 gives train RMSE 0.349, the target's standard deviation,
from epoch 6 to 120.
``--lr 0.01`` reproduces the paper's setting. The paper trains in MATLAB and names no optimiser;
MATLAB's ``trainingOptions`` for regression layers is used with Adam in the great
majority of such papers, so the optimiser is Adam (betas 0.9/0.999). The target is
standardised with the ``fit`` mean and standard deviation; the loss is MSE (MATLAB's
regression layer uses half-MSE, same minimiser). Gradients are clipped at norm 1 by
default: with lr 0.01 a post-norm Transformer otherwise takes occasional destructive
steps in the first epochs (see ``docs/stability.md`` for the measurement).

Early stopping: stop when the validation MSE has not improved (relative 1e-4) for
``patience`` epochs, and keep the weights of the best validation epoch.

Precision and CPU kernels: training runs in float32 by default (``--dtype float64`` is
available; the saved weights are float32 either way). torch picks its CPU kernels at start-up
(AVX-512, AVX2 or scalar, or what ``ATEN_CPU_CAPABILITY`` forces) and they round sums in a
different order, so hundreds of Adam epochs end in a different network on a different CPU:
the training is reproducible bit for bit on one kernel and thread count, not across kernels.
float64 does not cure this (measured on the shipped dataset, seed 1: its losses agree to 6
digits at epoch 10 and differ in the first digit by epoch 50; full runs stopped at epochs 791
and 386 with test RMSE 0.035 and 0.023) and is 2-6x slower, so it is not the default. What
holds across kernels is the quality of the result, within the tolerance stated in
``docs/stability.md#seeds-and-cpu-kernels``; the model records the kernel that trained it
(``training.cpu_capability``).
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from torch import nn

from stplan.stability.features import MinMaxScaling
from stplan.stability.model import LTRTransformer, ModelConfig

__all__ = ["TrainConfig", "TrainResult", "make_splits", "train_model"]


@dataclass(frozen=True)
class TrainConfig:
    """Training settings (defaults follow the paper's schedule)."""

    epochs: int = 5000  # upper limit of epochs
    lr: float = 1e-3  # initial learning rate (paper: 0.01, unstable here; module docstring)
    lr_decay: float = 0.5  # factor per step
    lr_step_epochs: int = 80  # epochs between lr steps
    optimizer: str = "adam"  # "adam" or "adamw"
    weight_decay: float = 0.0
    batch_size: int = 64
    grad_clip: float | None = 1.0  # max gradient norm, None = off
    patience: int = 300  # early-stopping patience [epochs]
    test_fraction: float = 0.3  # of the grid dataset
    val_fraction: float = 0.1  # of the training part
    calib_fraction: float = 0.2  # of the training part, only for datasets without a calib design
    log_w2: bool = True  # scale w2 on a log10 axis (see features.py)
    failure_weight: float = 0.3  # weight of the failure head's cross-entropy beside the LTR_max MSE (standardised units)
    log_target: bool = False  # regress log(LTR_max): the MSE then weighs relative errors (MAPE) evenly
    early_stop: str = "mse"  # what the validation watches: "mse" (the regression only) or "loss" (MSE + weighted cross-entropy)
    seed: int = 0
    dtype: str = "float32"  # training precision, float32 or float64 (module docstring: neither is kernel-independent)
    threads: int | None = 1  # torch intra-op threads during training (1: small batches gain nothing from more, and 1 survives a loaded machine; None: leave as is)
    max_seconds: float | None = None  # wall-clock limit, None = none

    def to_json(self) -> dict:
        return asdict(self)


@dataclass
class TrainResult:
    """A trained network with what produced it."""

    net: LTRTransformer
    scaling: MinMaxScaling
    y_mean: float
    y_std: float
    history: list[dict] = field(default_factory=list)
    best_epoch: int = 0
    epochs_run: int = 0
    seconds: float = 0.0
    stopped_by: str = ""


def make_splits(n: int, config: TrainConfig = TrainConfig(), external_calib: bool = False) -> dict[str, np.ndarray]:
    """Seeded disjoint index splits ``fit``, ``val``, ``calib``, ``test`` of ``range(n)`` (sorted).

    With ``external_calib`` the calibration rows come from elsewhere and ``calib`` is empty.
    """
    rng = np.random.default_rng(config.seed)
    perm = rng.permutation(n)
    n_test = int(round(config.test_fraction * n))
    test, part = perm[:n_test], perm[n_test:]
    n_val = int(round(config.val_fraction * part.size))
    n_cal = 0 if external_calib else int(round(config.calib_fraction * part.size))
    val, calib, fit = part[:n_val], part[n_val:n_val + n_cal], part[n_val + n_cal:]
    if fit.size == 0 or val.size == 0:
        raise ValueError(f"dataset of {n} rows too small for the split fractions")
    return {k: np.sort(v) for k, v in {"fit": fit, "val": val, "calib": calib, "test": test}.items()}


def _device_tensors(X: np.ndarray, y: np.ndarray | None = None, dtype=torch.float32):
    Xt = torch.tensor(X, dtype=dtype)  # a copy: the caller's array may be read-only
    return Xt if y is None else (Xt, torch.tensor(y, dtype=dtype))


def two_head_loss(out: torch.Tensor, y: torch.Tensor, failure: torch.Tensor, failure_weight: float = 1.0):
    """(total, mse, bce): the LTR_max MSE over the rows that did not fail plus the weighted failure cross-entropy.

    ``out`` is the network's ``(batch, 2)`` output, ``y`` the standardised LTR_max (any value on
    failed rows: it is not used there), ``failure`` 1.0 for a failed run, else 0.0.
    """
    ok = failure < 0.5
    n_ok = ok.sum()
    mse = ((out[:, 0] - y) ** 2 * ok).sum() / n_ok.clamp(min=1)
    bce = nn.functional.binary_cross_entropy_with_logits(out[:, 1], failure)
    return mse + failure_weight * bce, mse, bce


def _torch_dtype(name: str) -> torch.dtype:
    dtype = {"float32": torch.float32, "float64": torch.float64}.get(name)
    if dtype is None:
        raise ValueError(f"dtype must be float32 or float64, got {name!r}")
    return dtype


def _train_epoch(net, opt, Xf, yf, ff, gen, config: TrainConfig) -> float:
    """One pass over the fit rows in seeded random mini-batches; the mean loss (standardised units)."""
    net.train()
    n = Xf.shape[0]
    perm = torch.randperm(n, generator=gen)
    total = 0.0
    for i in range(0, n, config.batch_size):
        idx = perm[i:i + config.batch_size]
        opt.zero_grad(set_to_none=True)
        loss = two_head_loss(net(Xf[idx]), yf[idx], ff[idx], config.failure_weight)[0]
        loss.backward()
        if config.grad_clip:
            nn.utils.clip_grad_norm_(net.parameters(), config.grad_clip)
        opt.step()
        total += float(loss.detach()) * idx.numel()
    return total / n


def train_model(X_fit: np.ndarray, y_fit: np.ndarray, X_val: np.ndarray, y_val: np.ndarray,
                model_config: ModelConfig = ModelConfig(), config: TrainConfig = TrainConfig(),
                progress: bool = True, fail_fit: np.ndarray | None = None, fail_val: np.ndarray | None = None,
                ranges: dict[str, tuple[float, float]] | None = None) -> TrainResult:
    """Fit an :class:`LTRTransformer` on (X_fit, y_fit, fail_fit) with early stopping on the validation rows.

    Parameters
    ----------
    X_fit, X_val : ndarray, shape (n, 6)
        Features in SI units (see :mod:`stplan.stability.features`); scaling is fitted on X_fit.
    y_fit, y_val : ndarray, shape (n,)
        LTR_max targets (used on the rows that did not fail).
    model_config, config : ModelConfig, TrainConfig
    progress : bool
        Show a tqdm bar on stderr.
    fail_fit, fail_val : ndarray of bool, optional
        The failure flags (the classification target); default none failed.
    ranges : dict, optional
        Feature name -> (lo, hi) scaling range given instead of fitted (SI units; it must
        contain the fit rows' values), e.g. the design's curvature range.

    Returns
    -------
    TrainResult
        The network (eval mode, best validation epoch), scaling and history. The history's
        ``val_mse`` is the LTR_max MSE over the validation rows that did not fail, in LTR units,
        ``val_bce`` the failure cross-entropy; early stopping watches their weighted sum.
    """
    t0 = time.perf_counter()
    old_threads = torch.get_num_threads()
    if config.threads:
        torch.set_num_threads(config.threads)
    try:
        data = _prepare(X_fit, y_fit, fail_fit, X_val, y_val, fail_val, config, ranges)
        net, opt, sched = _build(model_config, config, data["dtype"])
        best, history, stopped_by, epoch = _fit_loop(net, opt, sched, data, config, progress, t0)
        net.load_state_dict(best[2])
        net = net.float().eval()  # the artefact and inference are float32 (a deterministic cast)
        return TrainResult(net, data["scaling"], data["y_mean"], data["y_std"], history, best[1], epoch,
                           time.perf_counter() - t0, stopped_by)
    finally:
        torch.set_num_threads(old_threads)


def _prepare(X_fit, y_fit, fail_fit, X_val, y_val, fail_val, config: TrainConfig, ranges=None) -> dict:
    """Scaled tensors of the fit and validation rows; target scaling from the fit rows that did not fail."""
    scaling = MinMaxScaling.fit(X_fit, log_w2=config.log_w2, ranges=ranges)
    y_fit = np.asarray(y_fit, dtype=np.float64)
    y_val = np.asarray(y_val, dtype=np.float64)
    fail_fit = np.zeros(y_fit.size, bool) if fail_fit is None else np.asarray(fail_fit, dtype=bool)
    fail_val = np.zeros(y_val.size, bool) if fail_val is None else np.asarray(fail_val, dtype=bool)
    if fail_fit.all():
        raise ValueError("every fit row failed: no LTR_max to regress")
    if config.log_target:
        # failed rows carry LTR_max 1 (log 0); their regression target is not used
        y_fit, y_val = np.log(np.clip(y_fit, 1e-6, None)), np.log(np.clip(y_val, 1e-6, None))
    y_mean = float(y_fit[~fail_fit].mean())
    y_std = float(y_fit[~fail_fit].std()) or 1.0
    dtype = _torch_dtype(config.dtype)
    Xf, yf = _device_tensors(scaling.transform(X_fit), (y_fit - y_mean) / y_std, dtype)
    Xv, yv = _device_tensors(scaling.transform(X_val), (y_val - y_mean) / y_std, dtype)
    return {"scaling": scaling, "y_mean": y_mean, "y_std": y_std, "dtype": dtype, "Xf": Xf, "yf": yf, "Xv": Xv, "yv": yv,
            "ff": torch.tensor(fail_fit, dtype=dtype), "fv": torch.tensor(fail_val, dtype=dtype)}


def _build(model_config: ModelConfig, config: TrainConfig, dtype):
    """The seeded network, its optimiser and the paper's step schedule."""
    # the weights' initialisation uses torch's global generator: fork it so that
    # training neither depends on nor disturbs the caller's torch RNG state
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed)
        net = LTRTransformer(model_config).to(dtype)
    opt_cls = {"adam": torch.optim.Adam, "adamw": torch.optim.AdamW}.get(config.optimizer)
    if opt_cls is None:
        raise ValueError(f"unknown optimizer {config.optimizer!r}")
    opt = opt_cls(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=config.lr_step_epochs, gamma=config.lr_decay)
    return net, opt, sched


def _fit_loop(net, opt, sched, d: dict, config: TrainConfig, progress: bool, t0: float):
    """Epochs until the limit, early stopping, divergence or the time limit; (best, history, stopped_by, epoch)."""
    from tqdm.auto import tqdm

    if config.early_stop not in ("loss", "mse"):
        raise ValueError(f"early_stop must be 'loss' or 'mse', got {config.early_stop!r}")
    gen = torch.Generator().manual_seed(config.seed + 1)  # data order
    best = (math.inf, 0, {k: v.detach().clone() for k, v in net.state_dict().items()})
    history: list[dict] = []
    stopped_by = "epochs"
    var = d["y_std"] ** 2
    bar = tqdm(range(1, config.epochs + 1), desc="train", unit="epoch", file=sys.stderr,
               disable=not progress, dynamic_ncols=True, mininterval=0.5)
    epoch = 0
    for epoch in bar:
        train_loss = _train_epoch(net, opt, d["Xf"], d["yf"], d["ff"], gen, config)
        lr = opt.param_groups[0]["lr"]
        sched.step()
        net.eval()
        with torch.no_grad():
            val_loss, val_mse, val_bce = (float(v) for v in two_head_loss(net(d["Xv"]), d["yv"], d["fv"], config.failure_weight))
        # losses are in standardised units; history keeps the MSE in target units (LTR, or log LTR)
        history.append({"epoch": epoch, "lr": lr, "train_loss": train_loss, "val_loss": val_loss,
                        "val_mse": val_mse * var, "val_bce": val_bce})
        if not math.isfinite(train_loss):
            stopped_by = "diverged"
            break
        watched = val_mse if config.early_stop == "mse" else val_loss
        if watched < best[0] * (1 - 1e-4):
            best = (watched, epoch, {k: v.detach().clone() for k, v in net.state_dict().items()})
        if progress and (epoch % 10 == 0 or epoch == 1):
            bar.set_postfix(val_rmse=f"{math.sqrt(val_mse * var):.4f}", val_bce=f"{val_bce:.4f}", best=best[1], refresh=False)
        if epoch - best[1] >= config.patience:
            stopped_by = "early_stopping"
            break
        if config.max_seconds is not None and time.perf_counter() - t0 > config.max_seconds:
            stopped_by = "time_limit"
            break
    bar.close()
    return best, history, stopped_by, epoch
