"""The surrogate's input features and their min-max scaling (paper eq 18).

Two feature sets: :data:`FEATURES`, the six below (artefact format 3, the shipped model), and
:data:`FEATURES_CG`, the same with the payload's CG height ``payload_cg_m`` [m] after the payload
(format 4, issue 21): a dataset with a ``payload_cg_m`` column trains the seven. A scaling
carries its set's names, and every index (w2, the condition columns) is read from them.

Features of the six, in this order (the order is also the token position of the positional
encoding, eq 19):

====  ==========  ======  =================================================
pos   name        unit    meaning
====  ==========  ======  =================================================
0     mu          [-]     tyre-road friction coefficient
1     speed       [m/s]   constant vehicle speed during the lane change
2     payload_kg  [kg]    semitrailer payload
3     kappa_rel   [1/m]   road curvature signed relative to the change direction
4     w1          [-]     path-fitness weight of the length term (always 1)
5     w2          [-]     path-fitness weight of the curvature term (ratio)
====  ==========  ======  =================================================

Road curvature (issue 14, curved highways). The roll model is mirror-symmetric, so a change
to the left in a left curve is the same manoeuvre as a change to the right in a right curve:
one signed number covers both, kappa_rel = road curvature (+ = the road turns left)
x sign(lateral offset of the candidate) (+ = the change goes to the left). kappa_rel > 0 is a
change to the inside of the curve, kappa_rel < 0 one to the outside, 0 the straight road
(:func:`relative_curvature`). Its domain is |kappa_rel| <= :data:`KAPPA_REL_MAX` = 1/500 1/m
(radius 500 m and more: the shipped alignments have 600 and 800 m); a query beyond it is an
:class:`~stplan.errors.InputError` at the boundary. kappa_rel sits among the conditions (the
first four columns, none on a log axis), which the boundary fills per call.

Reading of eq 18: the paper maps each feature's minimum and maximum *over the
dataset* to [0, 1]. The ranges are taken from the training split only (so the test
and held-out sets are scaled with ranges they did not influence) and stored with the
model. A feature that is constant in training (w1 = 1 always, as the paper fixes it)
has a zero range; it is mapped to 0 instead of dividing by zero, which keeps the token
(its embedding bias and position still reach the attention) without a NaN. A range can be
given instead of fitted (``MinMaxScaling.fit(..., ranges=...)``): the training takes the
design's declared curvature range, [-1/500, 1/500] 1/m, because the Latin hypercubes come
close to its ends without reaching them, and a query at R = 500 m would otherwise fall a
hair outside the training range.

Optional transform (a documented deviation, off only if ``log_w2=False``): the
cluster's ratios span three decades (100 ... 100 000) and are spaced geometrically, so a
linear min-max squeezes most of them next to 0. With ``log_w2=True`` the scaling is
applied to log10(w2). It is still eq 18, on a log axis.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stplan.errors import InputError

__all__ = ["FEATURES", "FEATURES_CG", "FEATURE_SETS", "FEATURE_UNITS", "KAPPA_REL_MAX", "KAPPA_REL_MAX_ANY", "N_CONDITIONS", "MinMaxScaling",
           "feature_matrix", "feature_set", "n_conditions", "relative_curvature", "check_road_curvature"]

FEATURES: tuple[str, ...] = ("mu", "speed", "payload_kg", "kappa_rel", "w1", "w2")
# the seven features of a surrogate that takes the payload's CG height (issue 21; artefact format 4):
# the CG after the payload, among the conditions a plan call fills
FEATURES_CG: tuple[str, ...] = ("mu", "speed", "payload_kg", "payload_cg_m", "kappa_rel", "w1", "w2")
FEATURE_SETS: tuple[tuple[str, ...], ...] = (FEATURES, FEATURES_CG)
FEATURE_UNITS: dict[str, str] = {"mu": "-", "speed": "m/s", "payload_kg": "kg", "payload_cg_m": "m", "kappa_rel": "1/m",
                                 "w1": "-", "w2": "-"}
KAPPA_REL_MAX = 1.0 / 500.0  # largest |road curvature| the shipped design covers [1/m] (radius 500 m)
# largest |road curvature| an artefact may declare in its training range [1/m] (radius 150 m: the ramps of
# issue 21; a model answers only inside its own recorded range)
KAPPA_REL_MAX_ANY = 1.0 / 150.0
N_CONDITIONS = 4  # the leading columns a plan call fills (six features): mu, speed, payload_kg, kappa_rel


def feature_set(n_columns: int) -> tuple[str, ...]:
    """The feature names of a matrix with ``n_columns`` columns (6: :data:`FEATURES`, 7: :data:`FEATURES_CG`)."""
    for names in FEATURE_SETS:
        if len(names) == n_columns:
            return names
    raise InputError(f"feature matrix must have {' or '.join(str(len(f)) for f in FEATURE_SETS)} columns "
                     f"({' / '.join(map(str, FEATURE_SETS))}), got {n_columns}")


def n_conditions(names: tuple[str, ...]) -> int:
    """The number of leading condition columns of a feature set (those before w1)."""
    return names.index("w1")


def feature_matrix(mu, speed, payload_kg, kappa_rel, w1, w2, payload_cg_m=None) -> np.ndarray:
    """Stack the features (SI units) into an ``(n, 6)`` float64 matrix, or ``(n, 7)`` with ``payload_cg_m``
    (:data:`FEATURES_CG` order); scalars broadcast."""
    values = (mu, speed, payload_kg, kappa_rel, w1, w2) if payload_cg_m is None else (
        mu, speed, payload_kg, payload_cg_m, kappa_rel, w1, w2)
    cols = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in values))
    return np.stack([np.ravel(c) for c in cols], axis=1)


def relative_curvature(road_curvature, lateral_offset) -> np.ndarray:
    """kappa_rel = road curvature x sign(lateral offset) [1/m]: + = a change to the inside of the curve.

    ``road_curvature`` is signed in the candidate's frame (+ = the road turns left),
    ``lateral_offset`` the candidate's signed offset (+ = a change to the left). A zero offset
    (no change) counts as a change to the left: the roll model is mirror-symmetric, so such a
    path is the same run either way.
    """
    return np.asarray(road_curvature, dtype=np.float64) * np.where(np.asarray(lateral_offset, dtype=np.float64) < 0, -1.0, 1.0)


def check_road_curvature(road_curvature) -> float:
    """``road_curvature`` as a float, or an :class:`InputError` when it is not a finite number.

    A curvature beyond the surrogate's domain (:data:`KAPPA_REL_MAX`) is not an error: the
    boundary judges such candidates by its fallback, as any condition outside its training ranges.
    """
    try:
        k = float(road_curvature)
    except (TypeError, ValueError):
        raise InputError(f"road_curvature must be a number [1/m], got {road_curvature!r}") from None
    if not np.isfinite(k):
        raise InputError(f"road_curvature must be finite [1/m], got {road_curvature!r}")
    return k


@dataclass(frozen=True)
class MinMaxScaling:
    """Per-feature min-max scaling to [0, 1] (eq 18) with the ranges stored.

    Attributes
    ----------
    lo, hi : tuple of float
        Per-feature minimum and maximum over the training split (after the optional
        log10 of w2), in the units of :data:`FEATURES`.
    log_w2 : bool
        Whether w2 is scaled on a log10 axis.
    """

    lo: tuple[float, ...]
    hi: tuple[float, ...]
    log_w2: bool = True
    names: tuple[str, ...] = field(default=FEATURES)

    @property
    def w2_index(self) -> int:
        return self.names.index("w2")

    @property
    def n_conditions(self) -> int:
        """The leading condition columns a plan call fills (mu, speed, payload [, CG], kappa_rel)."""
        return n_conditions(self.names)

    @classmethod
    def fit(cls, X: np.ndarray, log_w2: bool = True, ranges: dict[str, tuple[float, float]] | None = None) -> "MinMaxScaling":
        """Ranges from the rows of ``X`` (``(n, 6)`` or ``(n, 7)``, SI units: :func:`feature_set`); ``ranges``
        gives some features' ranges instead.

        A given range must contain every row's value of that feature (it replaces the data's
        extremes by the design's, it does not clip). Not for w2 (its axis may be logarithmic).
        """
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[0] == 0:
            raise InputError(f"feature matrix must be (n > 0, {len(FEATURES)} or {len(FEATURES_CG)}), got {X.shape}")
        names = feature_set(X.shape[1])
        Z = _pre(X, log_w2, names)
        if not np.all(np.isfinite(Z)):
            raise InputError("feature matrix contains non-finite values")
        lo, hi = Z.min(axis=0), Z.max(axis=0)
        for name, (r_lo, r_hi) in (ranges or {}).items():
            j = names.index(name)
            if name == "w2" or not (r_lo <= lo[j] and hi[j] <= r_hi):
                raise InputError(f"the given range [{r_lo:g}, {r_hi:g}] of {name} does not contain its data "
                                 f"[{lo[j]:g}, {hi[j]:g}] (and w2 takes none)")
            lo[j], hi[j] = r_lo, r_hi
        return cls(tuple(map(float, lo)), tuple(map(float, hi)), log_w2, names)

    def transform(self, X: np.ndarray) -> np.ndarray:
        """Map features to [0, 1] inside the training ranges (outside them: beyond [0, 1])."""
        Z = _pre(np.asarray(X, dtype=np.float64), self.log_w2, self.names)
        lo, span = np.asarray(self.lo), np.asarray(self.hi) - np.asarray(self.lo)
        safe = np.where(span > 0, span, 1.0)
        return np.where(span > 0, (Z - lo) / safe, 0.0)

    def inverse_transform(self, Xn: np.ndarray) -> np.ndarray:
        """Undo :meth:`transform` (a constant feature comes back as its training value)."""
        Xn = np.asarray(Xn, dtype=np.float64)
        lo, span = np.asarray(self.lo), np.asarray(self.hi) - np.asarray(self.lo)
        Z = lo + Xn * span
        if self.log_w2:
            Z = Z.copy()
            Z[:, self.w2_index] = 10.0 ** Z[:, self.w2_index]
        return Z

    def bounds(self, rtol: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
        """Per-feature training range widened by a small tolerance (in the scaled units of ``lo``/``hi``)."""
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)
        tol = rtol * np.maximum(np.abs(hi - lo), np.maximum(np.abs(lo), np.abs(hi))) + 1e-12
        return lo - tol, hi + tol

    def in_domain(self, X: np.ndarray, rtol: float = 1e-6) -> np.ndarray:
        """Boolean per row: every feature inside the training range (a small tolerance)."""
        Z = _pre(np.asarray(X, dtype=np.float64), self.log_w2, self.names)
        lo, hi = self.bounds(rtol)
        return np.all((Z >= lo) & (Z <= hi), axis=1)

    def transform_leading(self, values: np.ndarray) -> np.ndarray:
        """:meth:`transform` of the first ``k`` features (mu, speed, payload, kappa_rel, ...) given alone.

        ``values`` has ``k`` entries on its last axis: one row ``(k,)`` or ``(n, k)``. The fast
        path of a plan call, which changes only the conditions; w2, the one feature on a log
        axis, is never among them (at most the first five).
        """
        values = np.asarray(values, dtype=np.float64)
        k = values.shape[-1]
        if k > self.w2_index:
            raise ValueError(f"transform_leading covers the first {self.w2_index} features at most (w2 is on a log axis)")
        lo, span = np.asarray(self.lo[:k]), np.asarray(self.hi[:k]) - np.asarray(self.lo[:k])
        return np.where(span > 0, (values - lo) / np.where(span > 0, span, 1.0), 0.0)

    def to_json(self) -> dict:
        return {"names": list(self.names), "lo": list(self.lo), "hi": list(self.hi), "log_w2": self.log_w2,
                "units": [FEATURE_UNITS[n] for n in self.names]}

    @classmethod
    def from_json(cls, d: dict) -> "MinMaxScaling":
        names = tuple(d["names"])
        if names not in FEATURE_SETS:
            raise ValueError(f"feature names {names} are none of {' / '.join(map(str, FEATURE_SETS))}")
        lo, hi = tuple(map(float, d["lo"])), tuple(map(float, d["hi"]))
        if len(lo) != len(names) or len(hi) != len(names):
            raise ValueError("scaling ranges must have one entry per feature")
        return cls(lo, hi, bool(d["log_w2"]), names)


def _pre(X: np.ndarray, log_w2: bool, names: tuple[str, ...] = FEATURES) -> np.ndarray:
    if X.ndim == 1:
        X = X[None, :]
    if X.ndim != 2 or X.shape[1] != len(names):
        raise InputError(f"feature matrix must have {len(names)} columns {names}, got shape {X.shape}")
    if not log_w2:
        return X
    w2 = names.index("w2")
    if np.any(X[:, w2] <= 0):
        raise InputError("w2 must be positive (it is scaled on a log axis)")
    Z = X.copy()
    Z[:, w2] = np.log10(Z[:, w2])
    return Z
