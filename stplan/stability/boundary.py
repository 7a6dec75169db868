"""The surrogate roll-stability boundary of the planner.

``SurrogateBoundary`` evaluates every candidate of the path cluster in one forward
pass: features (mu, v, payload, kappa_rel, w1 = 1, w2 = the candidate's weight ratio) -> the
failure probability p(x) and the LTR_max estimate f(x) -> feasible iff p(x) < t (the
failure threshold calibrated for a 99.5 % recall of failures) and U(x) = f(x) + q(f) < 0.9
(split-conformal, 99 % by default; q(f) the offset of f's bin where the model carries
Mondrian offsets, else one q: docs/stability.md#coverage-by-predicted-ltr). A candidate called a failure reports LTR_max 1, the
value the physics boundary gives a failed run. It follows
:class:`stplan.boundary.StabilityBoundary`.

Road curvature: ``evaluate(..., road_curvature=k)`` takes the road's curvature [1/m] in the
candidate's own frame (the protocol's convention: + = the road turns left, as seen in the
frame where the candidate's ``lateral_offset`` has its sign) and forms the feature
kappa_rel = k x sign(lateral_offset) itself (+ = a change to the inside of the curve;
:func:`stplan.stability.features.relative_curvature`). |k| above 1/500 1/m is an
:class:`~stplan.errors.InputError`; the candidates' offsets are read only on a curve.

Speed: the candidate set of a planner is fixed, so its scaled w1/w2 columns are packed
once, the four condition columns (mu, v, payload, kappa_rel) are filled per call, and the
network runs in an ONNX Runtime session whose batch size is fixed at the candidate count
(:mod:`stplan.stability.runtime`); no torch is imported.

Domain: the network was trained on mu in [0.2, 1.0], v in [50, 110] km/h, payload in
[0, 40] t, kappa_rel in [-1/500, 1/500] 1/m and the cluster's ratios. A query outside those
training ranges is not
extrapolated: such candidates are handed to ``fallback`` (e.g. the physics boundary)
when one is given, otherwise they are marked infeasible with ``ltr_max`` NaN and
``upper`` inf. Either way an :class:`OutOfDomainWarning` says so once per boundary object,
in the units of the command line (km/h, t), and the boundary counts how many candidates
each boundary judged (:attr:`SurrogateBoundary.judged`, :meth:`SurrogateBoundary.used`), so
that a run can record the boundary it actually used.
"""
from __future__ import annotations

import warnings
from typing import Sequence

import numpy as np

from stplan.boundary import LTR_THRESHOLD, BoundaryVerdict
from stplan.errors import InputError
from stplan.stability.features import check_road_curvature, relative_curvature

__all__ = ["SurrogateBoundary", "load_surrogate", "OutOfDomainWarning"]


class OutOfDomainWarning(UserWarning):
    """A query lies outside the ranges the surrogate was trained on."""


def load_surrogate(path=None, check_hash: bool = True, expected_hash: str | None = None):
    """Load a trained surrogate model directory (default: the shipped ``stplan/data/surrogate``).

    Returns
    -------
    SurrogateModel
        See :mod:`stplan.stability.artefact`.
    """
    from stplan.stability.artefact import load_model

    return load_model(path, check_hash=check_hash, expected_hash=expected_hash)


class SurrogateBoundary:
    """Conformal surrogate boundary: feasible iff f(x) + q(f) < threshold.

    Parameters
    ----------
    model : SurrogateModel, str or Path, optional
        A loaded model or a model directory; default the shipped model.
    threshold : float
        LTR_max boundary (0.9, paper section 4).
    fallback : StabilityBoundary, optional
        Evaluates the candidates whose conditions lie outside the training domain.
    threads : int or None
        Accepted for compatibility; inference runs on one ONNX Runtime thread (the fastest
        for a 23-row batch, and it leaves the other cores to a batch study's process pool).
    """

    name = "surrogate"

    def __init__(self, model=None, threshold: float = LTR_THRESHOLD, fallback=None, threads: int | None = 1,
                 payload_cg_m: float | None = None):
        from stplan.stability.artefact import SurrogateModel

        if not isinstance(model, SurrogateModel):
            model = load_surrogate(model)
        self.model = model
        self._packed: tuple | None = None  # (ratios, scaled feature template, ratios in domain)
        lo, hi = model.scaling.bounds()
        # the conditions' training ranges (mu, speed, payload[, payload CG], kappa_rel)
        self._nc = model.scaling.n_conditions
        self._lo, self._hi = lo[:self._nc], hi[:self._nc]
        #: the payload's CG height [m] (None: the default rule); a model without the CG input answers only
        #: for the default rule, so another CG sends every candidate to the fallback
        self.payload_cg_m = payload_cg_m
        self.takes_cg = "payload_cg_m" in model.scaling.names
        # the design's cap on v^2 |kappa_rel| [m/s^2] (0: none): the corner of the box past it was never sampled
        design = (model.meta.get("dataset") or {}).get("design") or {}
        self.lateral_accel_max = float(design.get("lateral_accel_max") or 0.0)
        self._signs: tuple | None = None  # (the candidate paths, sign of each one's lateral offset, all one sign)
        self.threshold = float(threshold)
        self.fallback = fallback
        self.q = float(model.q)
        self._warned = False
        self._warned_domain = False
        #: candidates judged so far by the surrogate itself, by the fallback, and marked
        #: infeasible because they lay outside the training ranges without a fallback
        self.judged = {"surrogate": 0, "fallback": 0, "outside": 0}
        self.last_fallback = 0  # candidates of the last evaluate() judged by the fallback
        self.last_used = "surrogate"  # who judged the last evaluate(): surrogate, the fallback, or both
        trained = model.meta.get("dataset", {}).get("ratios")
        self._trained_ratios = None if trained is None else np.asarray(trained, dtype=float)

    def features(self, ratios: np.ndarray, mu: float, speed: float, payload_kg: float, kappa_rel=0.0,
                 payload_cg_m: float | None = None) -> np.ndarray:
        """The feature matrix of the candidates (SI units; ``kappa_rel`` one value or one per candidate):
        ``(n, 6)``, or ``(n, 7)`` with the payload CG for a model that takes it (``payload_cg_m``, else
        :meth:`cg_of` the payload)."""
        from stplan.stability.features import feature_matrix

        r = np.asarray(ratios, dtype=float)
        cg = (self.cg_of(payload_kg) if payload_cg_m is None else payload_cg_m) if self.takes_cg else None
        return feature_matrix(np.full(r.shape, mu), speed, payload_kg, kappa_rel, 1.0, r, payload_cg_m=cg)

    def cg_of(self, payload_kg: float) -> float:
        """The CG feature of a payload [m]: the boundary's CG, else the default rule's for that payload
        (``make_params`` keeps its own cache)."""
        if self.payload_cg_m is not None:
            return float(self.payload_cg_m)
        from stplan.vehicle import make_params

        return float(make_params(float(payload_kg)).payload_cg_m)

    def pack(self, ratios: np.ndarray) -> tuple:
        """``(ratios, template, ratio_ok)`` of a candidate set, cached per set: the scaled ``(n, 6)``
        float32 features with the w1, w2 columns filled (a plan call fills the four condition
        columns), and which ratios lie inside the training range."""
        if self._packed is not None and self._packed[0].shape == ratios.shape and np.array_equal(self._packed[0], ratios):
            return self._packed
        lo = self.model.scaling.lo
        # (the template's conditions are filled per call: here they sit at the training minimum, so that only
        # the ratios' domain is read)
        X = self.features(ratios, lo[0], lo[1], lo[2], lo[self._nc - 1], payload_cg_m=lo[3] if self.takes_cg else None)
        ratio_ok = self.model.scaling.in_domain(X)
        if self._trained_ratios is not None:
            known = np.isclose(ratios[:, None], self._trained_ratios[None, :], rtol=1e-6).any(axis=1)
            if not known.all() and not self._warned:
                warnings.warn("some candidate ratios are not among the ratios the surrogate was trained on: "
                              "its estimate then assumes the PSO-optimal path of that ratio", OutOfDomainWarning, stacklevel=3)
                self._warned = True
        self._packed = (ratios.copy(), self.model.scaling.transform(X).astype(np.float32), ratio_ok)
        return self._packed

    def change_signs(self, paths: Sequence) -> np.ndarray:
        """+1 for a candidate that changes left (``lateral_offset`` >= 0), -1 for one that changes right; cached per set.

        The cache holds the paths themselves, so a new set (or a mirrored one) is never
        answered with the signs of an old one.
        """
        if self._signs is not None and len(self._signs[0]) == len(paths) and all(
                a is b for a, b in zip(self._signs[0], paths)):
            return self._signs[1]
        offsets = []
        for i, p in enumerate(paths):
            w = getattr(p, "lateral_offset", None)
            if w is None:
                raise InputError(f"candidate {i} has no lateral_offset: on a curved road the surrogate needs the "
                                 "direction of each change")
            offsets.append(float(w))
        signs = relative_curvature(1.0, offsets)
        self._signs = (tuple(paths), signs, bool(signs.size) and bool(np.all(signs == signs[0])))
        return signs

    def evaluate(self, paths: Sequence, ratios: np.ndarray, mu: float, speed: float, payload_kg: float,
                 road_curvature: float = 0.0) -> BoundaryVerdict:
        """Verdict for each candidate (``ltr_max`` = f(x) or 1 for a predicted failure, ``upper`` = f(x) + q(f)).

        ``road_curvature`` [1/m] is the road's curvature in the candidates' frame (+ = the road
        turns left); beyond the training range (+-1/500 1/m) the candidates go to the fallback.
        """
        ratios = np.asarray(ratios, dtype=float)
        n = ratios.size
        if len(paths) != n:
            raise ValueError(f"{len(paths)} paths but {n} ratios")
        kappa = check_road_curvature(road_curvature)
        _, template, ratio_ok = self.pack(ratios)
        cond, in_range = self._conditions(paths, mu, speed, payload_kg, kappa)
        inside = ratio_ok & in_range
        ltr, upper, p = np.full(n, np.nan), np.full(n, np.inf), np.full(n, np.nan)
        if inside.any():
            Xn = template.copy()
            Xn[:, :self._nc] = self.model.scaling.transform_leading(cond)
            f, p_all = self.model.raw(Xn, batch=n)
            fail = p_all >= self.model.failure_threshold
            ltr[inside] = np.where(fail, 1.0, f)[inside]
            u = f + self.model.offset(f)
            upper[inside] = np.where(fail, np.maximum(u, 1.0), u)[inside]
            p[inside] = p_all[inside]
        feasible = inside & (upper < self.threshold) & ~(p >= self.model.failure_threshold)
        self.judged["surrogate"] += int(inside.sum())
        self.last_fallback = 0
        self.last_used = "surrogate"
        if not inside.all():
            self._judge_outside(np.flatnonzero(~inside), paths, ratios, (mu, speed, payload_kg, kappa), ltr, upper,
                                feasible)
        return BoundaryVerdict(ltr_max=ltr, upper=upper, feasible=feasible, failure_probability=p)

    def _conditions(self, paths, mu: float, speed: float, payload_kg: float, kappa: float):
        """The condition columns (mu, speed, payload, kappa_rel) and whether they lie in the training ranges.

        One row ``(4,)`` when every candidate sees the same kappa_rel (the straight road, or a
        candidate set that changes one way: the planner's), else one row per candidate.
        """
        k_rel = 0.0
        if kappa != 0.0:
            signs = self.change_signs(paths)
            k_rel = kappa * signs[0] if self._signs[2] else kappa * signs
        lead = (mu, speed, payload_kg, self.cg_of(payload_kg)) if self.takes_cg else (mu, speed, payload_kg)
        # a model without the CG input knows only the default rule's CG: another is outside its domain
        cg_ok = self.takes_cg or self.payload_cg_m is None
        driven = self.lateral_accel_max <= 0.0 or speed * speed * abs(kappa) <= self.lateral_accel_max * (1.0 + 1e-6)
        if np.ndim(k_rel) == 0:
            cond = np.array([*lead, k_rel])
            return cond, cg_ok and driven and bool(np.all((cond >= self._lo) & (cond <= self._hi)))
        cond = np.empty((len(paths), self._nc))
        cond[:, :-1] = lead
        cond[:, -1] = k_rel
        return cond, (cg_ok and driven) & np.all((cond >= self._lo) & (cond <= self._hi), axis=1)

    def _judge_outside(self, idx, paths, ratios, conditions, ltr, upper, feasible) -> None:
        """Candidates outside the training ranges: the fallback's verdict, or infeasible (arrays filled in place)."""
        n = ratios.size
        mu, speed, payload_kg, kappa = conditions
        if self.fallback is not None:
            sub = [paths[i] for i in idx]
            if kappa != 0.0:
                v = self.fallback.evaluate(sub, ratios[idx], mu, speed, payload_kg, road_curvature=kappa)
            else:  # a fallback written before the road-curvature keyword still works on the straight road
                v = self.fallback.evaluate(sub, ratios[idx], mu, speed, payload_kg)
            ltr[idx], upper[idx] = v.ltr_max, v.upper
            feasible[idx] = v.feasible
            self.judged["fallback"] += idx.size
            self.last_fallback = idx.size
            fb = getattr(self.fallback, "name", "fallback")
            self.last_used = fb if idx.size == n else f"surrogate+{fb}"
        else:
            self.judged["outside"] += idx.size
        self._warn_domain(mu, speed, payload_kg, kappa)

    def training_ranges(self) -> str:
        """The training ranges of mu, speed, payload and road curvature in command-line units."""
        from stplan.units import kg_to_t, mps_to_kmh

        lo, hi = self.model.scaling.lo, self.model.scaling.hi
        k = self._nc - 1
        cg = (f", payload CG {lo[3]:.3g}-{hi[3]:.3g} m" if self.takes_cg else ", the default payload CG")
        return (f"mu {lo[0]:.3g}-{hi[0]:.3g}, {mps_to_kmh(lo[1]):.0f}-{mps_to_kmh(hi[1]):.0f} km/h, "
                f"{kg_to_t(lo[2]):.3g}-{kg_to_t(hi[2]):.3g} t{cg}, road curvature {lo[k]:.3g} to {hi[k]:.3g} 1/m")

    def _warn_domain(self, mu: float, speed: float, payload_kg: float, kappa: float = 0.0) -> None:
        if self._warned_domain:
            return
        from stplan.units import kg_to_t, mps_to_kmh

        curve = f", road curvature {kappa:.3g} 1/m" if kappa else ""
        cg = f", payload CG {self.payload_cg_m:.3g} m" if self.payload_cg_m is not None else ""
        where = (f"mu {mu:g}, {mps_to_kmh(speed):.3g} km/h, {kg_to_t(payload_kg):.3g} t{cg}{curve} lie outside the surrogate's "
                 f"training ranges ({self.training_ranges()})")
        if self.fallback is not None:
            what = f"those candidates are judged by the {getattr(self.fallback, 'name', 'fallback')} boundary instead"
        else:
            what = "those candidates are marked infeasible"
        warnings.warn(f"{where}: {what}", OutOfDomainWarning, stacklevel=3)
        self._warned_domain = True

    def used(self) -> str:
        """The boundary that actually judged the candidates so far.

        ``"surrogate"`` (also before any evaluation), the fallback's name (every candidate
        lay outside the training ranges), or ``"surrogate+<fallback>"`` (some did).
        """
        fb = getattr(self.fallback, "name", "fallback")
        n_s, n_f = self.judged["surrogate"], self.judged["fallback"]
        if n_f and n_s:
            return f"surrogate+{fb}"
        if n_f:
            return fb
        return "surrogate"

    def __repr__(self) -> str:
        bins = f", q per bin {[round(b, 4) for b in self.model.q_bins]}" if self.model.q_bins else ""
        return f"SurrogateBoundary(model={self.model.path}, q={self.q:.4f}{bins}, threshold={self.threshold})"
