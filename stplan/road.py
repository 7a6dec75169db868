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

Hand-written because it is small and specific: sumolib reads SUMO's polylines but does not
integrate curvature profiles, and no maintained Python package provides a Frenet frame over
a tabulated reference with the conventions the roll model's driver needs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import cumulative_simpson

from stplan.errors import InputError

__all__ = ["RoadReference", "ROAD_SPACING", "Segment", "Alignment", "SEGMENT_KINDS"]

ROAD_SPACING = 0.5  # default sample spacing of a reference line [m]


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
