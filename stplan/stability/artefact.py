"""The trained surrogate as a small, pickle-free model directory.

Layout of a model directory::

    model.onnx    the network for inference (ONNX, a protobuf: no pickle), exported by
                  the training command from the trained torch module
    model.pt      the same weights as a torch state dict, loaded with
                  torch.load(weights_only=True): for re-export and fine-tuning only
    model.json    format tag, architecture, feature scaling ranges, target scaling,
                  conformal q and alpha (and the Mondrian offsets per bin of the
                  estimate, ``conformal.bins``), failure threshold, LTR threshold, metrics,
                  training config and history summary, dataset metadata, roll-model
                  hash, sha256 of model.onnx and model.pt
    splits.json   row indices (into the training pool: grid + train design) of fit/val/calib/test
    (optional)    ltr_dataset.parquet + ltr_dataset.json: the data it was trained on

Inference runs in ONNX Runtime, not torch (docs/stability.md#speed): one plan call asks
for the 23 candidates of the cluster at one condition, a tiny graph for which torch's
per-operator dispatch costs more than the arithmetic. ONNX Runtime with the batch size
fixed at the candidate count (``add_free_dimension_override_by_name``: its shape
arithmetic folds away) evaluates the 23 candidates in about half the time of the frozen
TorchScript trace, and the planner no longer imports torch (about 1 s of ``stplan plan``).
The exported graph gives the torch module's outputs to float32 rounding
(``meta["onnx"]["max_abs_diff_to_torch"]``); all recorded metrics are those of the
ONNX model, the one the planner runs.

Loading checks, in order: model.json parses and carries the format tag (a foreign JSON
is an :class:`~stplan.errors.ArtefactError`), its numbers can make a valid boundary
(:func:`check_values`: conformal q finite and >= 0, alpha in (0, 1), threshold in (0, 1],
Mondrian offsets, where given, finite and at least q over increasing bin edges,
the six feature names in order, finite, ordered and physical scaling ranges, a positive
target spread, a failure threshold in [0, 1]), model.onnx matches the recorded sha256 (a
corrupted file is an ``ArtefactError``) and ONNX Runtime accepts it; model.pt is checked the
same way when it is loaded (``SurrogateModel.net``). A roll-model hash that differs from ``stplan.vehicle.MODEL_HASH`` does not
stop the load: the surrogate is then a model of another vehicle, which is a
:class:`RollModelMismatchWarning`.
"""
from __future__ import annotations

import hashlib
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stplan.errors import ArtefactError
from stplan.io import atomic_dir, atomic_write_json
from stplan.stability.features import FEATURE_UNITS, MinMaxScaling
from stplan.stability.config import ModelConfig

__all__ = ["FORMAT", "FORMAT_VERSION", "SurrogateModel", "save_model", "load_model", "RollModelMismatchWarning",
           "default_model_dir", "shipped_model_available", "current_model_hash"]

FORMAT = "stplan-ltr-surrogate"
# 2: two outputs (LTR_max, failure logit), ONNX inference; 3: six features (road curvature kappa_rel);
# 4: seven, the payload's CG height among them (stplan.stability.features.FEATURES_CG). This stplan reads 3 and 4
# and writes the one its features need.
FORMAT_VERSION = 4
READS = (3, 4)
#: what each older format lacks, for the one-line error that asks for a retrain
_OLDER = {1: "one output, TorchScript inference", 2: "five features, no road-curvature input"}


class RollModelMismatchWarning(UserWarning):
    """The surrogate was trained on a roll model other than the current one."""


def default_model_dir() -> Path:
    """The shipped model directory ``stplan/data/surrogate``."""
    return Path(__file__).resolve().parent.parent / "data" / "surrogate"


def shipped_model_available() -> bool:
    """True when a trained surrogate ships in ``stplan/data/surrogate`` (checked without torch)."""
    d = default_model_dir()
    return (d / "model.json").is_file() and (d / "model.pt").is_file()


def current_model_hash() -> str | None:
    """``stplan.vehicle.MODEL_HASH``, or None when the vehicle package is not available."""
    try:
        from stplan.vehicle import MODEL_HASH
    except ImportError:
        return None
    return str(MODEL_HASH)


@dataclass
class SurrogateModel:
    """A trained surrogate: the network (ONNX), scalings, conformal offset, failure threshold, provenance.

    The boundary it defines (docs/stability.md#the-boundary): a candidate is unsafe when the
    failure probability p(x) reaches ``failure_threshold`` or the conformal upper bound
    U(x) = f(x) + q of LTR_max reaches ``threshold``. Methods take features in SI units,
    ``(n, 6)`` in the order of :data:`stplan.stability.features.FEATURES`.
    """

    config: ModelConfig
    onnx: bytes  # the exported network (model.onnx)
    scaling: MinMaxScaling
    y_mean: float  # target scaling of LTR_max, or of log LTR_max (fit rows that did not fail)
    y_std: float
    q: float = float("nan")  # conformal offset of LTR_max [-] (marginal)
    alpha: float = 0.01  # miscoverage of the upper bound
    #: Mondrian offsets (stplan.stability.conformal.binned_quantiles): edges of the bins of the
    #: estimate f [-] and one offset per bin [-], each >= q; empty: q for every estimate
    q_edges: tuple[float, ...] = ()
    q_bins: tuple[float, ...] = ()
    threshold: float = 0.9  # LTR_max boundary
    log_target: bool = False  # the regression output is log LTR_max
    failure_threshold: float = 0.5  # p(failure) at or above which a candidate is unsafe
    alpha_failure: float = 0.005  # allowed miss rate of failures behind failure_threshold
    meta: dict = field(default_factory=dict)  # the rest of model.json
    splits: dict | None = None
    path: Path | None = None
    _net: object = field(default=None, repr=False, compare=False)  # the torch module, loaded on demand
    _sessions: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def net(self):
        """The torch module (for re-export and fine-tuning; inference uses the ONNX model)."""
        if self._net is None:
            if self.path is None:
                raise ArtefactError("this surrogate has no torch weights (no model directory)")
            self._net = _load_torch_net(self.path, self.config, self.meta)
        return self._net

    def session(self, batch: int | None = None):
        """The ONNX Runtime session for a fixed ``batch`` size, or a free one (cached)."""
        from stplan.stability.runtime import make_session

        if batch not in self._sessions:
            try:
                self._sessions[batch] = make_session(self.onnx, batch)
            except Exception as exc:  # onnxruntime raises its own types for a bad graph
                where = self.path or "the surrogate"
                raise ArtefactError(f"{where}: model.onnx cannot be run ({type(exc).__name__}: "
                                    f"{' '.join(str(exc).split())[:200]})") from None
        return self._sessions[batch]

    def raw(self, Xn: np.ndarray, batch: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(LTR_max estimate f, failure probability p) for *scaled* features ``Xn``."""
        from stplan.stability.runtime import run

        out = run(self.session(batch), Xn).astype(np.float64)
        f = out[:, 0] * self.y_std + self.y_mean
        if self.log_target:
            f = np.exp(f)
        p = 0.5 * (1.0 + np.tanh(0.5 * out[:, 1]))  # the logistic function without overflow
        return f, p

    def outputs(self, X: np.ndarray, batch_size: int = 65536) -> tuple[np.ndarray, np.ndarray]:
        """(f, p) per row: the LTR_max estimate and the failure probability."""
        Xn = self.scaling.transform(np.asarray(X, dtype=np.float64))
        f, p = np.empty(Xn.shape[0]), np.empty(Xn.shape[0])
        for i in range(0, Xn.shape[0], batch_size):
            f[i:i + batch_size], p[i:i + batch_size] = self.raw(Xn[i:i + batch_size])
        return f, p

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Point estimate f(x) of LTR_max per row (meaningful where the run does not fail)."""
        return self.outputs(X)[0]

    def failure_probability(self, X: np.ndarray) -> np.ndarray:
        """p(x): the estimated probability that the run fails (off path, wheel lift, rollover)."""
        return self.outputs(X)[1]

    def offset(self, f: np.ndarray) -> np.ndarray | float:
        """The conformal offset q(f) of each estimate: its bin's (Mondrian) offset, or the marginal q."""
        if not self.q_bins:
            return self.q
        from stplan.stability.conformal import bin_offsets

        return bin_offsets(f, self.q_edges, self.q_bins)

    def upper(self, X: np.ndarray) -> np.ndarray:
        """Conservative bound U(x) = f(x) + q(f(x))."""
        f = self.predict(X)
        return f + self.offset(f)

    def safe(self, f: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The boundary's verdict from (f, p): p below the failure threshold and f + q(f) below the LTR threshold."""
        f = np.asarray(f)
        return (np.asarray(p) < self.failure_threshold) & (f + self.offset(f) < self.threshold)

    def combined(self, f: np.ndarray, p: np.ndarray) -> np.ndarray:
        """One LTR_max estimate per row in the dataset's convention: 1 for a predicted failure, else f."""
        return np.where(np.asarray(p) >= 0.5, 1.0, np.minimum(f, 1.0))

    @property
    def roll_model_hash(self) -> str | None:
        return self.meta.get("roll_model_hash")


def _load_torch_net(d: Path, config: ModelConfig, meta: dict):
    """The torch module of model directory ``d`` (model.pt checked against its recorded sha256)."""
    import torch

    from stplan.stability.model import LTRTransformer

    weights_path = d / "model.pt"
    if not weights_path.is_file():
        raise ArtefactError(f"no torch weights in {d}: expected model.pt")
    expected = meta.get("weights_sha256")
    if expected and _sha256(weights_path) != expected:
        raise ArtefactError(f"{weights_path} is corrupted: its sha256 differs from the one in model.json")
    try:
        state = torch.load(weights_path, map_location="cpu", weights_only=True)
        net = LTRTransformer(config)
        net.load_state_dict(state, strict=True)
    except Exception as exc:  # torch raises several types for bad pickles/zip archives/shapes
        raise ArtefactError(f"{weights_path} cannot be loaded as the recorded architecture ({type(exc).__name__}: "
                            f"{' '.join(str(exc).split())[:200]})") from None
    return net.eval()


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def save_model(model: SurrogateModel, out_dir, extra_files: dict[str, Path] | None = None,
               overwrite: bool = True) -> Path:
    """Write ``model`` as a model directory (atomically: the folder appears complete or not at all).

    Parameters
    ----------
    model : SurrogateModel
    out_dir : path
    extra_files : dict, optional
        name -> existing file copied into the directory (e.g. the dataset).
    overwrite : bool
        Replace an existing directory.
    """
    import shutil

    import torch

    out_dir = Path(out_dir)
    net = model.net
    with atomic_dir(out_dir, overwrite=overwrite) as tmp:
        torch.save(net.state_dict(), tmp / "model.pt")
        (tmp / "model.onnx").write_bytes(model.onnx)
        doc = dict(model.meta)
        doc.update({
            "format": FORMAT,
            "format_version": format_of(model.scaling.names),
            "architecture": model.config.to_json(),
            "scaling": model.scaling.to_json(),
            "target_scaling": {"mean": model.y_mean, "std": model.y_std, "log": model.log_target},
            "conformal": {**doc.get("conformal", {}), "q": model.q, "alpha": model.alpha,
                          **({"bins": {**doc.get("conformal", {}).get("bins", {}), "edges": list(model.q_edges),
                                       "q": list(model.q_bins)}} if model.q_bins else {})},
            "failure": {**doc.get("failure", {}), "threshold": model.failure_threshold, "alpha": model.alpha_failure},
            "threshold": model.threshold,
            "weights_sha256": _sha256(tmp / "model.pt"),
            "onnx_sha256": _sha256(tmp / "model.onnx"),
        })
        atomic_write_json(tmp / "model.json", doc)
        if model.splits is not None:
            atomic_write_json(tmp / "splits.json", {k: np.asarray(v).tolist() for k, v in model.splits.items()})
        for name, src in (extra_files or {}).items():
            shutil.copyfile(src, tmp / name)
    return out_dir


def _bad(meta_path: Path, what: str) -> ArtefactError:
    return ArtefactError(f"{meta_path}: {what}; the surrogate is not used (retrain it with `stplan stability train`)")


def check_values(meta_path: Path, config: ModelConfig, scaling: MinMaxScaling, y_mean: float, y_std: float, q: float,
                 alpha: float, threshold: float, n_calib=None, failure_threshold: float = 0.5) -> None:
    """Raise :class:`ArtefactError` unless the numbers of ``model.json`` can make a valid boundary.

    A conformal offset ``q < 0`` or NaN would call candidates feasible whose predicted LTR
    is above the boundary (a truck that rolls over with ``status: ok``); an infinite ``q``
    (a calibration set too small for ``alpha``) would reject every candidate. The feature
    names must be the six features in order, the scaling ranges finite, ordered and
    physical (:mod:`stplan.limits`; the road curvature within +-1/500 1/m), the target scaling finite with a positive spread, the
    failure threshold a probability.
    """
    if not (isinstance(q, float) and math.isfinite(q)):
        why = f" (its calibration set of {n_calib} rows is too small for alpha = {alpha:g})" if math.isinf(q) else ""
        raise _bad(meta_path, f"conformal.q = {q!r} is not a finite number{why}")
    if q < 0:
        raise _bad(meta_path, f"conformal.q = {q!r} is negative: the upper bound f + q would lie below the estimate")
    if not 0.0 < alpha < 1.0:
        raise _bad(meta_path, f"conformal.alpha = {alpha!r} is not in (0, 1)")
    if not (isinstance(failure_threshold, float) and 0.0 <= failure_threshold <= 1.0):
        raise _bad(meta_path, f"failure.threshold = {failure_threshold!r} is not a probability in [0, 1]")
    if not (math.isfinite(threshold) and 0.0 < threshold <= 1.0):
        raise _bad(meta_path, f"threshold = {threshold!r} is not an LTR boundary in (0, 1]")
    if not (math.isfinite(y_mean) and math.isfinite(y_std) and y_std > 0):
        raise _bad(meta_path, f"target_scaling (mean {y_mean!r}, std {y_std!r}) needs a finite mean and a positive std")
    _check_scaling(meta_path, config, scaling)


def _check_scaling(meta_path: Path, config: ModelConfig, scaling: MinMaxScaling) -> None:
    """The feature names in order and finite, ordered, physical scaling ranges."""
    from stplan.limits import MU, PAYLOAD, PAYLOAD_CG, TRUCK_SPEED

    from stplan.stability.features import FEATURE_SETS, KAPPA_REL_MAX_ANY

    names = tuple(scaling.names)
    if names not in FEATURE_SETS or config.n_features != len(names):
        raise _bad(meta_path, f"features {names} ({config.n_features} inputs) are none of "
                              f"{' / '.join(map(str, FEATURE_SETS))}")
    lo, hi = np.asarray(scaling.lo, dtype=float), np.asarray(scaling.hi, dtype=float)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi)):
        raise _bad(meta_path, f"scaling ranges lo {list(lo)} / hi {list(hi)} are not finite with lo <= hi")
    physical = {"mu": (0.0, MU.hi), "speed": (0.0, TRUCK_SPEED.si()[1]), "payload_kg": PAYLOAD.si(),
                "payload_cg_m": (PAYLOAD_CG.lo, PAYLOAD_CG.hi), "kappa_rel": (-KAPPA_REL_MAX_ANY, KAPPA_REL_MAX_ANY),
                "w1": (0.0, math.inf)}
    for name, (p_lo, p_hi) in physical.items():
        if name not in names:
            continue
        i = names.index(name)
        tol = 1e-9 * max(1.0, abs(p_hi) if math.isfinite(p_hi) else 1.0)
        if lo[i] < p_lo - tol or hi[i] > p_hi + tol or (name == "w1" and lo[i] <= 0):
            raise _bad(meta_path, f"scaling range of {name} [{lo[i]:g}, {hi[i]:g}] lies outside the physical "
                                  f"range [{p_lo:g}, {p_hi:g}] {FEATURE_UNITS[name]}")
    w2 = names.index("w2")
    if not scaling.log_w2 and lo[w2] <= 0:
        raise _bad(meta_path, f"scaling range of w2 starts at {lo[w2]:g}: the weight ratio is positive")


def load_model(path=None, check_hash: bool = True, expected_hash: str | None = None) -> SurrogateModel:
    """Load a model directory (default: the shipped one) without importing torch.

    Parameters
    ----------
    path : path, optional
        Model directory (or its model.json / model.onnx path); default the shipped model.
    check_hash : bool
        Compare the recorded roll-model hash with ``expected_hash``.
    expected_hash : str, optional
        Roll-model hash the surrogate must match; default ``stplan.vehicle.MODEL_HASH``.

    Raises
    ------
    ArtefactError
        Missing, foreign or corrupted files.

    Warns
    -----
    RollModelMismatchWarning
        The recorded roll-model hash differs from the current ``stplan.vehicle.MODEL_HASH``.
    """
    d = Path(path) if path is not None else default_model_dir()
    if d.is_file():  # accept the model.json or model.onnx path too
        d = d.parent
    meta_path, onnx_path = d / "model.json", d / "model.onnx"
    if not meta_path.is_file() or not onnx_path.is_file():
        hint = " (train one with `stplan stability train`)" if path is None else ""
        raise ArtefactError(f"no surrogate model in {d}: expected model.json and model.onnx{hint}")
    meta = _read_meta(meta_path)
    numbers = _numbers(meta_path, meta)
    onnx = onnx_path.read_bytes()
    expected = meta.get("onnx_sha256")
    if not expected or hashlib.sha256(onnx).hexdigest() != expected:
        raise ArtefactError(f"{onnx_path} is corrupted: its sha256 differs from the one in model.json")
    model = SurrogateModel(onnx=onnx, meta=meta, splits=_read_splits(d), path=d, **numbers)
    model.session(None)  # ONNX Runtime parses the graph now: a bad file fails here, not in the first plan call
    if check_hash:
        current = expected_hash or current_model_hash()
        recorded = meta.get("roll_model_hash")
        if current is not None and recorded != current:
            warnings.warn(f"surrogate {d} was trained on roll model {recorded}, the current roll model is {current}: "
                          "its LTR estimates describe another vehicle model; retrain with `stplan stability dataset` "
                          "and `stplan stability train`", RollModelMismatchWarning, stacklevel=2)
    return model


def _read_meta(meta_path: Path) -> dict:
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ArtefactError(f"{meta_path} is not a valid JSON file ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ArtefactError(f"{meta_path} is not an stplan surrogate model (format tag {FORMAT!r} missing)")
    version = meta.get("format_version")
    if version not in READS:
        what = f" ({_OLDER[version]})" if version in _OLDER else ""
        raise ArtefactError(f"{meta_path} has format version {version}{what}, this stplan reads "
                            f"{' and '.join(map(str, READS))}: make a new dataset and retrain it with "
                            "`stplan stability dataset` and `stplan stability train`")
    return meta


def format_of(names: tuple[str, ...]) -> int:
    """The artefact format of a model with these features: 3 for the six, 4 with the payload CG."""
    from stplan.stability.features import FEATURES_CG

    return 4 if tuple(names) == FEATURES_CG else 3


def _numbers(meta_path: Path, meta: dict) -> dict:
    """The typed numbers of model.json, checked by :func:`check_values`."""
    try:
        config = ModelConfig.from_json(meta["architecture"])
        scaling = MinMaxScaling.from_json(meta["scaling"])
        y_mean = float(meta["target_scaling"]["mean"])
        y_std = float(meta["target_scaling"]["std"])
        q = meta["conformal"]["q"]
        q = float("inf") if q is None else float(q)
        alpha = float(meta["conformal"]["alpha"])
        threshold = float(meta.get("threshold", 0.9))
        log_target = bool(meta["target_scaling"].get("log", False))
        failure_threshold = float(meta["failure"]["threshold"])
        alpha_failure = float(meta["failure"]["alpha"])
        bins = meta["conformal"].get("bins") or {}
        q_edges = tuple(float(e) for e in bins.get("edges", ()))
        q_bins = tuple(float("inf") if b is None else float(b) for b in bins.get("q", ()))
    except (KeyError, TypeError, ValueError) as exc:
        raise ArtefactError(f"{meta_path} is incomplete or malformed ({type(exc).__name__}: {exc})") from None
    check_values(meta_path, config, scaling, y_mean, y_std, q, alpha, threshold, meta.get("conformal", {}).get("n_calib"),
                 failure_threshold)
    if meta.get("format_version") != format_of(scaling.names):
        raise _bad(meta_path, f"format version {meta.get('format_version')} with the features {tuple(scaling.names)}: "
                              f"those are format {format_of(scaling.names)}'s")
    _check_bins(meta_path, q, q_edges, q_bins)
    return {"config": config, "scaling": scaling, "y_mean": y_mean, "y_std": y_std, "q": q, "alpha": alpha,
            "threshold": threshold, "failure_threshold": failure_threshold, "alpha_failure": alpha_failure,
            "log_target": log_target, "q_edges": q_edges, "q_bins": q_bins}


def _check_bins(meta_path: Path, q: float, edges: tuple[float, ...], q_bins: tuple[float, ...]) -> None:
    """Mondrian offsets that make a valid bound: increasing finite edges, one finite offset >= q per bin."""
    if not edges and not q_bins:
        return
    if len(q_bins) != len(edges) + 1:
        raise _bad(meta_path, f"conformal.bins has {len(edges)} edges and {len(q_bins)} offsets (needs edges + 1)")
    if not all(math.isfinite(e) for e in edges) or any(b <= a for a, b in zip(edges, edges[1:])):
        raise _bad(meta_path, f"conformal.bins.edges {list(edges)} are not finite and increasing")
    if not all(math.isfinite(b) and b >= q for b in q_bins):
        raise _bad(meta_path, f"conformal.bins.q {list(q_bins)} must be finite and at least the marginal q = {q!r} "
                              "(a bin's bound below the marginal one would lose its guarantee)")


def _read_splits(d: Path) -> dict | None:
    if not (d / "splits.json").is_file():
        return None
    try:
        return {k: np.asarray(v, dtype=np.int64) for k, v in json.loads((d / "splits.json").read_text()).items()}
    except (json.JSONDecodeError, TypeError, ValueError) as exc:
        raise ArtefactError(f"{d / 'splits.json'} is malformed ({exc})") from None
