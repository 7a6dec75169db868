"""Road reference lines: a lane centreline tabulated uniformly in arc length.

A lane change on a curved road is described in the road's own (Frenet) frame: a station
``s`` along a reference line (the centre of the lane the truck starts in) and a lateral
offset ``d`` from it (+ = to the left of the direction of travel). A straight road is the
special case whose reference line is the x axis, where ``(s, d) = (x, y)`` and every path
is what it was before curved roads existed (docs/road.md).

:class:`RoadReference` holds the line as samples uniform in ``s``: world position, heading
and signed curvature (+ = turning left). It is built from a curvature profile
``kappa(s)`` (straights, clothoids and arcs are piecewise-linear curvature), integrated
once: heading exactly (trapezoid on a piecewise-linear profile), position by the cumulative
Simpson rule on a grid four times finer than the samples.

Between samples the line is a cubic Hermite curve: position with the unit tangent of the
sampled heading as its derivative, heading with the sampled curvature as its derivative, and
curvature linear (:meth:`RoadReference.at`). For a table made by :meth:`from_curvature` on a
profile whose knots are samples, the heading increments are the trapezoid integrals of the
curvature, and then the Hermite heading is exactly the integral of the linear curvature (the
cubic degenerates to that quadratic): heading, curvature and curvature rate agree with each
other, which the exact curvature of Frenet paths relies on (:mod:`stplan.frenet`). Before the
first and after the last sample the line continues along the end tangent with zero curvature.

:meth:`RoadReference.to_world` maps road coordinates ``(s, d)`` to the world,
:meth:`RoadReference.to_frenet` back: the nearest sample (``scipy.spatial.cKDTree``) starts a
Newton iteration on ``(p - r(s)) . t(s) = 0``, the exact inverse of ``to_world``'s
``p = r(s) + d n(s)``.

Hand-written because it is small and specific: sumolib reads SUMO's polylines but does not
integrate curvature profiles, and no maintained Python package provides a Frenet frame over
a tabulated reference with the conventions the roll model's driver needs.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from stplan.errors import InputError

__all__ = ["RoadReference", "RoadPoint", "RoadPose", "FrenetPoint", "ROAD_SPACING", "Segment", "Alignment",
           "SEGMENT_KINDS", "curvature_range", "lane_curvature"]

ROAD_SPACING = 0.5  # default sample spacing of a reference line [m]


class RoadPoint(NamedTuple):
    """The reference line at some stations (arrays of the stations' shape)."""

    x: np.ndarray  # world position [m]
    y: np.ndarray  # world position [m]
    heading: np.ndarray  # direction of travel [rad]
    curvature: np.ndarray  # signed curvature, + = turning left [1/m]


class RoadPose(NamedTuple):
    """World position of road coordinates ``(s, d)`` and the heading of the line of constant ``d`` there."""

    x: np.ndarray  # [m]
    y: np.ndarray  # [m]
    heading: np.ndarray  # [rad]


class FrenetPoint(NamedTuple):
    """Road coordinates of world points."""

    s: np.ndarray  # station along the reference [m]
    d: np.ndarray  # lateral offset, + = left of the direction of travel [m]


def _float_or_array(a: np.ndarray):
    return float(a) if a.ndim == 0 else a


def _readonly(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class RoadReference:
    """A reference line sampled uniformly in arc length.

    Attributes
    ----------
    s0 : float
        Station of the first sample [m].
    ds : float
        Sample spacing in arc length [m].
    x, y : ndarray
        World position of the samples [m].
    heading : ndarray
        Direction of travel [rad], counter-clockwise from +x, continuous (not wrapped).
    curvature : ndarray
        Signed curvature [1/m]; + = turning left.
    name : str
        What the line is (``"straight"``, an alignment name, ...).
    """

    s0: float
    ds: float
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray
    name: str = "road"
    params: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        arrays = {k: _readonly(getattr(self, k)) for k in ("x", "y", "heading", "curvature")}
        n = arrays["x"].size
        if n < 2 or any(a.shape != (n,) for a in arrays.values()):
            raise InputError("RoadReference needs at least two samples, all arrays of one length")
        if not (math.isfinite(self.ds) and self.ds > 0.0):
            raise InputError(f"RoadReference.ds must be a positive number, got {self.ds!r}")
        for k, a in arrays.items():
            if not np.all(np.isfinite(a)):
                raise InputError(f"RoadReference.{k} must be finite")
            object.__setattr__(self, k, a)
        object.__setattr__(self, "s0", float(self.s0))
        object.__setattr__(self, "ds", float(self.ds))
        object.__setattr__(self, "params", dict(self.params))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_curvature(cls, length: float, curvature_at, origin: tuple[float, float] = (0.0, 0.0),
                       heading: float = 0.0, s0: float = 0.0, ds: float = ROAD_SPACING,
                       name: str = "road", params: dict | None = None) -> "RoadReference":
        """Integrate a curvature profile into a reference line.

        Parameters
        ----------
        length : float
            Arc length of the line [m] (rounded up to whole samples).
        curvature_at : callable
            ``kappa(s)`` [1/m] for an array of stations measured from the line's start
            (0 .. length); piecewise linear for straights, clothoids and arcs.
        origin, heading : tuple of float, float
            World position [m] and heading [rad] at the start.
        s0 : float
            Station of the start [m].
        ds : float
            Sample spacing [m].
        name, params
            What the line is and what made it.

        Returns
        -------
        RoadReference
        """
        if not (math.isfinite(length) and length > 0.0):
            raise InputError(f"road length must be a positive number, got {length!r}")
        from scipy.integrate import cumulative_simpson  # 0.3 s to import: only building a line needs it

        n = int(math.ceil(length / ds - 1e-9)) + 1
        fine = np.linspace(0.0, (n - 1) * ds, 4 * (n - 1) + 1)
        kappa = np.asarray(curvature_at(fine), dtype=float) * np.ones_like(fine)
        theta = heading + np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * np.diff(fine))])
        x = origin[0] + cumulative_simpson(np.cos(theta), x=fine, initial=0.0)
        y = origin[1] + cumulative_simpson(np.sin(theta), x=fine, initial=0.0)
        return cls(s0=s0, ds=ds, x=x[::4], y=y[::4], heading=theta[::4], curvature=kappa[::4], name=name,
                   params=params or {})

    @classmethod
    def straight(cls, length: float, origin: tuple[float, float] = (0.0, 0.0), heading: float = 0.0,
                 s0: float = 0.0, ds: float = ROAD_SPACING) -> "RoadReference":
        """A straight line; with the defaults the x axis from ``s0``, where ``(s, d) = (x, y)``."""
        if not (math.isfinite(length) and length > 0.0):
            raise InputError(f"road length must be a positive number, got {length!r}")
        n = int(math.ceil(length / ds - 1e-9)) + 1
        s = np.arange(n) * ds
        c, sn = math.cos(heading), math.sin(heading)
        return cls(s0=s0, ds=ds, x=origin[0] + c * s, y=origin[1] + sn * s, heading=np.full(n, heading),
                   curvature=np.zeros(n), name="straight", params={"length_m": float(length)})

    @classmethod
    def arc(cls, curvature: float, length: float, origin: tuple[float, float] = (0.0, 0.0), heading: float = 0.0,
            s0: float = 0.0, ds: float = ROAD_SPACING) -> "RoadReference":
        """A circular arc of constant signed ``curvature`` [1/m] (+ = to the left)."""
        return cls.from_curvature(length, lambda s: np.full_like(s, float(curvature)), origin, heading, s0, ds,
                                  name="arc", params={"curvature_1_m": float(curvature), "length_m": float(length)})

    # ------------------------------------------------------------------ properties
    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.x.size)

    @property
    def s(self) -> np.ndarray:
        """Stations of the samples [m]."""
        return self.s0 + self.ds * np.arange(self.n)

    @property
    def s_end(self) -> float:
        """Station of the last sample [m]."""
        return self.s0 + self.ds * (self.n - 1)

    @property
    def is_straight(self) -> bool:
        """Zero curvature everywhere."""
        return bool(np.all(self.curvature == 0.0))

    def packed(self) -> tuple[float, float, np.ndarray, np.ndarray, np.ndarray]:
        """``(s0, ds, x, y, heading)`` for the roll model's kernels."""
        return self.s0, self.ds, np.ascontiguousarray(self.x), np.ascontiguousarray(self.y), np.ascontiguousarray(self.heading)

    def mirrored(self) -> "RoadReference":
        """The mirror image about the x axis: a left curve becomes a right one (``y``, heading, curvature change sign)."""
        return RoadReference(s0=self.s0, ds=self.ds, x=self.x, y=-self.y, heading=-self.heading,
                             curvature=-self.curvature, name=self.name,
                             params={**self.params, "mirrored": not self.params.get("mirrored", False)})

    # ------------------------------------------------------------------ evaluation
    def at(self, s) -> RoadPoint:
        """The line at stations ``s`` [m] (any shape).

        Cubic Hermite between samples (position with the tangent, heading with the curvature
        as derivative), curvature linear; along the end tangents with zero curvature outside
        ``[s0, s_end]``.

        Parameters
        ----------
        s : array_like
            Stations [m].

        Returns
        -------
        RoadPoint
            ``x, y`` [m], ``heading`` [rad], ``curvature`` [1/m]; floats for a scalar ``s``.
        """
        x, y, heading, kappa, _ = self._evaluate(s)
        return RoadPoint(*(_float_or_array(a) for a in (x, y, heading, kappa)))

    def curvature_rate(self, s) -> np.ndarray | float:
        """``d(curvature)/ds`` [1/m^2] at stations ``s`` [m]: the slope of the linear curvature, 0 outside."""
        return _float_or_array(self._evaluate(s)[4])

    def to_world(self, s, d) -> RoadPose:
        """World position of road coordinates: ``r(s) + d n(s)``, ``n`` the left unit normal.

        Parameters
        ----------
        s : array_like
            Stations [m].
        d : array_like
            Lateral offsets [m], + = left of the direction of travel (broadcast with ``s``).

        Returns
        -------
        RoadPose
            ``x, y`` [m] and ``heading`` [rad] of the line of constant offset through the
            point (parallel to the reference, so the reference's heading at ``s``).
        """
        s, d = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(d, dtype=float))
        x, y, heading, _, _ = self._evaluate(s)
        return RoadPose(_float_or_array(x - d * np.sin(heading)), _float_or_array(y + d * np.cos(heading)),
                        _float_or_array(heading))

    def to_frenet(self, x, y, iterations: int = 20) -> FrenetPoint:
        """Road coordinates ``(s, d)`` of world points: the inverse of :meth:`to_world`.

        The nearest sample (k-d tree) starts a Newton iteration on
        ``g(s) = (p - r(s)) . t(s) = 0``, whose derivative is ``-(1 - kappa d)``; it
        converges to machine precision in a few steps for points nearer to the line than
        its radius of curvature (``|kappa d| < 1``). Where the line comes back near itself
        (a hairpin) the nearest branch is taken.

        Parameters
        ----------
        x, y : array_like
            World positions [m] (broadcast together).
        iterations : int
            Most Newton steps.

        Returns
        -------
        FrenetPoint
            ``s`` [m] (outside ``[s0, s_end]`` along the end tangents) and ``d`` [m].
        """
        px, py = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        if not (np.all(np.isfinite(px)) and np.all(np.isfinite(py))):
            raise InputError("to_frenet needs finite world positions")
        shape = px.shape
        px, py = px.ravel(), py.ravel()
        _, i = self._tree.query(np.column_stack((px, py)))
        s = self.s0 + self.ds * np.asarray(i, dtype=float)
        for _ in range(int(iterations)):
            rx, ry, heading, kappa, _ = self._evaluate(s)
            c, sn = np.cos(heading), np.sin(heading)
            ex, ey = px - rx, py - ry
            d = ey * c - ex * sn
            # beyond the centre of curvature (kappa d >= 1) the projection is not unique: bounded steps
            step = (ex * c + ey * sn) / np.maximum(1.0 - kappa * d, 0.1)
            s = s + step
            if np.max(np.abs(step), initial=0.0) < 1e-11:
                break  # d moves by |step| * |g| / |p - r|, far below the step: no re-evaluation
        else:
            rx, ry, heading, _, _ = self._evaluate(s)
            d = (py - ry) * np.cos(heading) - (px - rx) * np.sin(heading)
        return FrenetPoint(_float_or_array(s.reshape(shape)), _float_or_array(d.reshape(shape)))

    def offset_curvature(self, s, d) -> np.ndarray | float:
        """Curvature of the line of constant offset ``d`` [m] at stations ``s`` [m]: ``kappa / (1 - kappa d)`` [1/m].

        Raises
        ------
        InputError
            If an offset reaches the centre of curvature (``kappa d >= 1``).
        """
        s, d = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(d, dtype=float))
        kappa = self._evaluate(s)[3]
        a = 1.0 - kappa * d
        if np.any(a <= 0.0):
            raise InputError("an offset reaches the road's centre of curvature (kappa * d >= 1)")
        return _float_or_array(kappa / a)

    def _evaluate(self, s) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """x, y, heading, curvature and curvature rate at stations ``s`` (arrays of its shape)."""
        s = np.asarray(s, dtype=float)
        if not np.all(np.isfinite(s)):
            raise InputError("road stations must be finite")
        u = (s - self.s0) / self.ds
        i = np.clip(np.floor(u), 0, self.n - 2).astype(np.intp)
        t = np.clip(u - i, 0.0, 1.0)
        t2 = t * t
        t3 = t2 * t
        h00, h01 = 2.0 * t3 - 3.0 * t2 + 1.0, 3.0 * t2 - 2.0 * t3
        h10, h11 = self.ds * (t3 - 2.0 * t2 + t), self.ds * (t3 - t2)
        cos, sin, th, k = self._cos, self._sin, self.heading, self.curvature
        x = h00 * self.x[i] + h10 * cos[i] + h01 * self.x[i + 1] + h11 * cos[i + 1]
        y = h00 * self.y[i] + h10 * sin[i] + h01 * self.y[i + 1] + h11 * sin[i + 1]
        heading = h00 * th[i] + h10 * k[i] + h01 * th[i + 1] + h11 * k[i + 1]
        kappa = k[i] + t * (k[i + 1] - k[i])
        rate = (k[i + 1] - k[i]) / self.ds
        before, after = u < 0.0, u > self.n - 1
        if np.any(before) or np.any(after):
            ahead = np.where(before, s - self.s0, s - self.s_end)
            x = np.where(before, self.x[0] + ahead * cos[0], np.where(after, self.x[-1] + ahead * cos[-1], x))
            y = np.where(before, self.y[0] + ahead * sin[0], np.where(after, self.y[-1] + ahead * sin[-1], y))
            heading = np.where(before, th[0], np.where(after, th[-1], heading))
            outside = before | after
            kappa = np.where(outside, 0.0, kappa)
            rate = np.where(outside, 0.0, rate)
        return x, y, heading, kappa, rate

    @functools.cached_property
    def _cos(self) -> np.ndarray:
        return np.cos(self.heading)

    @functools.cached_property
    def _sin(self) -> np.ndarray:
        return np.sin(self.heading)

    @functools.cached_property
    def _tree(self):
        from scipy.spatial import cKDTree  # imported when first needed: the planner's import stays light

        return cKDTree(np.column_stack((self.x, self.y)))


# ----------------------------------------------------------------------------- alignments
SEGMENT_KINDS = ("straight", "clothoid", "arc")


@dataclass(frozen=True)
class Segment:
    """One element of a highway alignment.

    ``straight``: zero curvature over ``length_m``. ``arc``: constant curvature
    ``1 / radius_m`` turning ``direction`` ("left" or "right") over ``length_m``.
    ``clothoid``: a transition whose curvature changes linearly over ``length_m`` from the
    curvature at the end of the previous element to that at the start of the next one
    (zero at either end of the alignment), so that curvature is continuous.
    """

    kind: str  # "straight", "clothoid" or "arc"
    length_m: float  # arc length of the element [m]
    radius_m: float = math.inf  # arc: radius [m]
    direction: str = "left"  # arc: "left" or "right" (seen in the direction of travel)

    def __post_init__(self) -> None:
        if self.kind not in SEGMENT_KINDS:
            raise InputError(f"alignment segment kind must be one of {', '.join(SEGMENT_KINDS)}, got {self.kind!r}")
        if not (math.isfinite(self.length_m) and self.length_m > 0.0):
            raise InputError(f"alignment segment length_m must be a positive number, got {self.length_m!r}")
        if self.kind == "arc":
            if not (math.isfinite(self.radius_m) and self.radius_m >= 50.0):
                raise InputError(f"arc radius_m must be a number of at least 50 m, got {self.radius_m!r}")
            if self.direction not in ("left", "right"):
                raise InputError(f"arc direction must be 'left' or 'right', got {self.direction!r}")

    @property
    def curvature(self) -> float:
        """Signed curvature of an arc [1/m] (+ = left); 0 for a straight; NaN for a clothoid."""
        if self.kind == "arc":
            return (1.0 if self.direction == "left" else -1.0) / self.radius_m
        return 0.0 if self.kind == "straight" else math.nan


@dataclass(frozen=True)
class Alignment:
    """A highway alignment: straights, clothoid transitions and arcs, in order of travel."""

    segments: tuple[Segment, ...]
    name: str = "custom"

    def __post_init__(self) -> None:
        if not self.segments:
            raise InputError("an alignment needs at least one segment")
        object.__setattr__(self, "segments", tuple(self.segments))

    @property
    def length(self) -> float:
        """Total arc length [m]."""
        return float(sum(seg.length_m for seg in self.segments))

    def knots(self) -> tuple[np.ndarray, np.ndarray]:
        """Stations [m] and curvatures [1/m] of the piecewise-linear curvature profile."""
        ends = [0.0]
        for seg in self.segments:
            ends.append(ends[-1] + seg.length_m)
        fixed = [seg.curvature for seg in self.segments]
        s_k, k_k = [], []
        for i, seg in enumerate(self.segments):
            if seg.kind == "clothoid":
                before = next((c for c in reversed(fixed[:i]) if not math.isnan(c)), 0.0)
                after = next((c for c in fixed[i + 1:] if not math.isnan(c)), 0.0)
                k0, k1 = before, after
            else:
                k0 = k1 = seg.curvature
            s_k += [ends[i], ends[i + 1]]
            k_k += [k0, k1]
        return np.array(s_k), np.array(k_k)

    def curvature_at(self, s) -> np.ndarray:
        """Signed curvature [1/m] at stations ``s`` [m] from the start (0 outside)."""
        s_k, k_k = self.knots()
        s = np.asarray(s, dtype=float)
        # np.interp with repeated stations takes the right-hand value at a jump
        return np.where((s < 0.0) | (s > s_k[-1]), 0.0, np.interp(s, s_k, k_k))

    def reference(self, origin: tuple[float, float] = (0.0, 0.0), heading: float = 0.0,
                  ds: float = ROAD_SPACING) -> RoadReference:
        """The alignment's line as a :class:`RoadReference` starting at ``origin``."""
        return RoadReference.from_curvature(self.length, self.curvature_at, origin, heading, 0.0, ds, name=self.name,
                                            params={"segments": [vars(seg) for seg in self.segments]})


# ----------------------------------------------------------------------------- curvature queries
def curvature_range(reference: RoadReference, s0: float, s1: float) -> tuple[float, float]:
    """(smallest, largest) curvature [1/m] of a :class:`RoadReference` over stations ``[s0, s1]``."""
    k = np.asarray(reference.curvature)
    i0 = max(int((s0 - reference.s0) / reference.ds), 0)
    i1 = min(int(math.ceil((s1 - reference.s0) / reference.ds)) + 1, k.size)
    seg = k[i0:i1] if i1 > i0 else k[-1:]
    return float(seg.min()), float(seg.max())


def lane_curvature(kappa: float, offset: float) -> float:
    """Curvature [1/m] of the line ``offset`` [m] to the left of a line of curvature ``kappa``."""
    return kappa / (1.0 - kappa * offset)
