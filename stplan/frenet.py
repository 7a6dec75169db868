"""Lane-change paths in the road (Frenet) frame, mapped to the world with their exact curvature.

A lane change on any road is an offset profile ``d(s)`` along a :class:`~stplan.road.RoadReference`:
the canonical :class:`~stplan.path.ReferencePath` ``y(x)`` read with ``x`` as the station ``s``
and ``y`` as the lateral offset ``d`` (+ = left). On the straight road whose reference is
the x axis ``(s, d) = (x, y)``, so a :class:`FrenetPath` there is its ``ReferencePath``
(tested to 1e-12). The road frame, and what it means for the cluster, the cost and the
metrics, is described in docs/road.md.

World curve and exact curvature
-------------------------------
The world point is ``P(s) = r(s) + d(s) n(s)``, ``r`` the reference, ``t`` and ``n`` its unit
tangent and left normal, ``kappa_r`` its curvature (``t' = kappa_r n``, ``n' = -kappa_r t``).
With ``a = 1 - kappa_r d`` and primes for ``d/ds``::

    P'  = a t + d' n
    P'' = -(kappa_r' d + 2 kappa_r d') t + (kappa_r a + d'') n

so the world heading is ``theta_r + atan2(d', a)``, the arc length ``dsigma/ds = sqrt(a^2 + d'^2)``
and the signed curvature ``(P' x P'') / |P'|^3``::

    kappa = (a^2 kappa_r + a d'' + d' (kappa_r' d + 2 kappa_r d')) / (a^2 + d'^2)^(3/2)

the standard Frenet-to-Cartesian conversion (Werling, Ziegler, Kammel, Thrun, "Optimal
trajectory generation for dynamic street scenarios in a Frenet frame", ICRA 2010; written
there as ``((d'' + (kappa_r' d + kappa_r d') tan dtheta) cos^2 dtheta / a + kappa_r) cos dtheta / a``,
the same expression). ``d'`` and ``d''`` come from the path's analytic heading and curvature
(``d' = tan psi``, ``d'' = kappa_p (1 + d'^2)^(3/2)``), ``kappa_r`` and ``kappa_r'`` from the
road table: nothing is differenced. On a straight road it reduces to ``kappa_p``; at a
constant offset to ``kappa_r / (1 - kappa_r d)``.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from stplan.errors import InputError
from stplan.path import ReferencePath
from stplan.road import RoadReference

__all__ = ["FrenetPath", "WorldSamples", "frenet_path", "frenet_to_world"]


class WorldSamples(NamedTuple):
    """A curve given in road coordinates, in the world (arrays of the stations' shape)."""

    x: np.ndarray  # [m]
    y: np.ndarray  # [m]
    heading: np.ndarray  # direction of travel [rad], continuous
    curvature: np.ndarray  # signed curvature, + = turning left [1/m]
    speed_ratio: np.ndarray  # d(world arc length)/ds = sqrt((1 - kappa_r d)^2 + d'^2) [-]


def frenet_to_world(road: RoadReference, s, d, d1, d2) -> WorldSamples:
    """Map a curve ``d(s)`` given with its derivatives to world position, heading and exact curvature.

    Parameters
    ----------
    road : RoadReference
        The reference line.
    s : array_like
        Stations [m].
    d, d1, d2 : array_like
        Offset ``d`` [m], ``d' = dd/ds`` [-] and ``d'' = d2d/ds2`` [1/m] at ``s``.

    Returns
    -------
    WorldSamples

    Raises
    ------
    InputError
        If the curve reaches the road's centre of curvature (``kappa_r d >= 1``), where the
        offset curve has a cusp.
    """
    s, d, d1, d2 = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (s, d, d1, d2)))
    xr, yr, theta_r, kappa_r, rate = road._evaluate(s)
    a = 1.0 - kappa_r * d
    if np.any(a <= 0.0):
        raise InputError("the path reaches the road's centre of curvature (kappa * d >= 1)")
    q = a * a + d1 * d1
    speed = np.sqrt(q)
    curvature = (a * a * kappa_r + a * d2 + d1 * (rate * d + 2.0 * kappa_r * d1)) / (q * speed)
    return WorldSamples(
        x=xr - d * np.sin(theta_r),
        y=yr + d * np.cos(theta_r),
        heading=theta_r + np.arctan2(d1, a),
        curvature=curvature,
        speed_ratio=speed,
    )


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _offset_derivatives(path: ReferencePath) -> tuple[np.ndarray, np.ndarray]:
    """``d' = dy/dx`` and ``d'' = d2y/dx2`` at the samples, from the analytic heading and curvature."""
    d1 = np.tan(path.heading)
    return d1, path.curvature * (1.0 + d1 * d1) ** 1.5


def _cumulative_trapezoid(f: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.concatenate(([0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(x))))


@dataclass(frozen=True, eq=False)
class FrenetPath:
    """A lane change laid along a road: an offset profile and its world curve.

    Attributes
    ----------
    road : RoadReference
        The reference line (the centre of the start lane, or any line the offsets are measured from).
    path : ReferencePath
        The offset profile, placed: ``path.x`` are road stations [m], ``path.y`` offsets [m]
        (make it with :func:`frenet_path`).
    x, y : ndarray
        World position of the samples [m] (one per sample of ``path``).
    heading : ndarray
        World heading [rad].
    curvature : ndarray
        Exact signed world curvature [1/m]: road and manoeuvre together.
    sigma : ndarray
        World arc length from the first sample [m].
    """

    road: RoadReference
    path: ReferencePath
    x: np.ndarray = field(init=False, repr=False)
    y: np.ndarray = field(init=False, repr=False)
    heading: np.ndarray = field(init=False, repr=False)
    curvature: np.ndarray = field(init=False, repr=False)
    sigma: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.road, RoadReference):
            raise InputError(f"FrenetPath.road must be a RoadReference, got {type(self.road).__name__}")
        if not isinstance(self.path, ReferencePath):
            raise InputError(f"FrenetPath.path must be a ReferencePath, got {type(self.path).__name__}")
        s, d = self.path.x, self.path.y
        d1, d2 = _offset_derivatives(self.path)
        world = frenet_to_world(self.road, s, d, d1, d2)
        # sigma = the path's own arc length + the road's share, integrated as a difference that
        # is exactly 0 where the road is straight (so sigma is path.s there, bit for bit):
        # sqrt(a^2 + d'^2) - sqrt(1 + d'^2) = (a^2 - 1) / (sqrt(a^2 + d'^2) + sqrt(1 + d'^2))
        kappa_r = self.road._evaluate(s)[3]
        a = 1.0 - kappa_r * d
        excess = (a * a - 1.0) / (world.speed_ratio + np.sqrt(1.0 + d1 * d1))
        sigma = (self.path.s - self.path.s[0]) + _cumulative_trapezoid(excess, s)
        for name, value in (("x", world.x), ("y", world.y), ("heading", world.heading),
                            ("curvature", world.curvature), ("sigma", sigma)):
            object.__setattr__(self, name, _readonly(value))

    # ------------------------------------------------------------------ road coordinates
    @property
    def s(self) -> np.ndarray:
        """Stations of the samples [m] (``path.x``)."""
        return self.path.x

    @property
    def d(self) -> np.ndarray:
        """Lateral offsets of the samples [m] (``path.y``), + = left of the reference."""
        return self.path.y

    @functools.cached_property
    def road_curvature(self) -> np.ndarray:
        """Curvature of the reference at the samples' stations [1/m]."""
        return _readonly(self.road._evaluate(self.path.x)[3])

    def at(self, s) -> WorldSamples:
        """The world curve at any stations ``s`` [m], before and after the manoeuvre at its constant end offsets.

        Between samples the offset is the path's cubic Hermite interpolation
        (:meth:`~stplan.path.ReferencePath.y_at`), its derivatives those of
        ``heading_at`` / ``curvature_at``; at the samples this is the exact curve.
        """
        s = np.asarray(s, dtype=float)
        d1 = np.tan(np.asarray(self.path.heading_at(s)))
        d2 = np.asarray(self.path.curvature_at(s)) * (1.0 + d1 * d1) ** 1.5
        return frenet_to_world(self.road, s, self.path.y_at(s), d1, d2)

    # ------------------------------------------------------------------ summary figures
    @property
    def s_length(self) -> float:
        """Extent of the manoeuvre in station ``s_end - s_start`` [m] (the ``x_length`` of the canonical frame)."""
        return self.path.x_length

    @property
    def length(self) -> float:
        """World arc length of the manoeuvre [m]."""
        return float(self.sigma[-1])

    @property
    def lateral_offset(self) -> float:
        """Offset at the end minus offset at the start [m] (+ = to the left)."""
        return self.path.lateral_offset

    @property
    def mean_abs_curvature(self) -> float:
        """Station average of the world ``|curvature|``, ``(1/s_length) * integral |kappa| ds`` [1/m].

        Road and manoeuvre together: the "average curvature of the path" of the paper's
        tables on a curved road. On the straight x-axis road it is
        :attr:`ReferencePath.mean_abs_curvature` (the x-average).
        """
        return float(np.trapezoid(np.abs(self.curvature), self.path.x) / self.s_length)

    @property
    def max_abs_curvature(self) -> float:
        """Largest world ``|curvature|`` on the samples [1/m]."""
        return float(np.max(np.abs(self.curvature)))

    def summary(self) -> dict[str, Any]:
        """Plain-JSON summary: the offset profile's summary plus the road and the world figures."""
        return {
            **self.path.summary(),
            "road": self.road.name,
            "s_start": float(self.path.x[0]),
            "d_start": float(self.path.y[0]),
            "world_length": self.length,
            "world_mean_abs_curvature": self.mean_abs_curvature,
            "world_max_abs_curvature": self.max_abs_curvature,
        }

    def __repr__(self) -> str:
        return (
            f"FrenetPath(road={self.road.name!r}, path={self.path.name!r}, s=[{self.path.x[0]:.3f}, "
            f"{self.path.x[-1]:.3f}] m, offset={self.lateral_offset:.3f} m, length={self.length:.3f} m, "
            f"mean|k|={self.mean_abs_curvature:.5f} 1/m)"
        )


def frenet_path(path: ReferencePath, road: RoadReference, s_start: float | None = None,
                d_start: float = 0.0) -> FrenetPath:
    """Lay a canonical lane-change path along a road.

    Parameters
    ----------
    path : ReferencePath
        The lane change in the canonical frame (its x read as station, y as offset).
    road : RoadReference
        The reference line.
    s_start : float, optional
        Station where the change starts [m]; the road's first station by default.
    d_start : float
        Offset of the start from the reference [m] (0: the truck starts on the line).

    Returns
    -------
    FrenetPath

    Examples
    --------
    >>> from stplan.path import bspline_path
    >>> fp = frenet_path(bspline_path(15.0, 30.0), RoadReference.straight(200.0))
    >>> round(fp.length - bspline_path(15.0, 30.0).length, 12)
    0.0
    """
    s_start = road.s0 if s_start is None else float(s_start)
    d_start = float(d_start)
    if not (np.isfinite(s_start) and np.isfinite(d_start)):
        raise InputError(f"s_start and d_start must be finite, got {s_start!r} and {d_start!r}")
    return FrenetPath(road=road, path=path.translated(s_start, d_start))
