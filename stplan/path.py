"""Lane-change path geometry: the :class:`ReferencePath` container and the paper's B-spline.

A lane-change path is a function ``y(x)`` of the **tractor rear-axle centre** (the paper,
section 3.1: "the B-spline trajectory is designed to align with the center of the tractor's
rear axle"). Canonical frame: the path starts at ``(0, 0)`` heading along +x and ends on
the target lane centre at ``y = lateral_offset`` (+3.75 m = one lane to the left, negative
= to the right). Before its start and after its end the path continues as straight lines
``y = y_start`` and ``y = y_end`` (heading 0, curvature 0); see ``docs/architecture.md``.

The B-spline (paper eq 8-9; docs/paper_readings.md#r5-b-spline)
----------------------------------------------------------------
Cubic (degree 3, order k = 4) B-spline with six control points and the clamped
("quasi-uniform") knot vector ``[0, 0, 0, 0, 1/3, 2/3, 1, 1, 1, 1]``::

    A = (0, 0)              B = (k1/2, 0)             C = (k1, 0)
    D = (k1 + k2, W)        E = (k1 + k2 + k1/2, W)   F = (2 k1 + k2, W)

``A, B, C`` lie on the current lane centre line, ``D, E, F`` on the target lane centre line
(``AB = BC = DE = EF = k1/2``, ``k2`` is the longitudinal distance from C to D). Because the
knots are clamped the curve starts at A and ends at F; because the first (last) three control
points are collinear with the lane, the first and second derivatives there are parallel to
the lane, so heading and curvature are exactly zero at both ends.

Two facts make the geometry cheap and exact:

* the knots do not depend on ``(k1, k2)`` and the control points are linear in them,
  ``x_c = k1 a + k2 b`` and ``y_c = W b`` with ``a = (0, 1/2, 1, 1, 3/2, 2)`` and
  ``b = (0, 0, 0, 1, 1, 1)``. So ``x(u)``, ``y(u)`` and their derivatives are a fixed
  basis matrix times these vectors (:func:`basis_matrices`); ``y(u)`` does not depend on
  ``(k1, k2)`` at all. :mod:`stplan.pso` uses this to evaluate the fitness of a whole swarm
  with two matrix products.
* the x control coordinates are non-decreasing and strictly increasing overall for
  ``k1 > 0``, so ``x'(u) > 0`` on ``[0, 1]`` (a B-spline derivative is a positive
  combination of the control-point differences): ``x(u)`` is invertible and the path is a
  function ``y(x)``. :func:`bspline_path` samples it uniformly in x by inverting ``x(u)``
  (interpolated start, then Newton to machine precision).

Heading and signed curvature are analytic, ``psi = atan2(y', x')`` and
``kappa = (x' y'' - y' x'') / (x'^2 + y'^2)^(3/2)`` (positive = turning left); arc length
is integrated in u (Gauss-Legendre between consecutive samples).

Averages of curvature
---------------------
``ReferencePath.mean_abs_curvature`` is the x-average of ``|kappa|`` over the path,
``(1/x_length) * integral |kappa| dx`` (trapezoidal rule on the samples). This is the
"average curvature of the path" of the paper's tables 5-8 and the figure the path
cluster reports for each candidate. The PSO fitness uses the u-average instead (the paper's
discrete mean over points uniform in the spline parameter; :func:`bspline_metrics`,
:mod:`stplan.cluster`).
"""
from __future__ import annotations

import bisect
import functools
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline

from stplan.errors import InputError

__all__ = [
    "LANE_WIDTH",
    "DEGREE",
    "KNOTS",
    "DEFAULT_SPACING",
    "ReferencePath",
    "control_points",
    "bspline_curve",
    "bspline_path",
    "uniform_x_grid",
    "basis_matrices",
    "BSplineMetrics",
    "bspline_metrics",
    "METRIC_POINTS",
    "CONTROL_X_K1",
    "CONTROL_X_K2",
    "CONTROL_Y",
]

LANE_WIDTH = 3.75  # standard lane width (paper section 2) [m]
DEGREE = 3  # cubic: order k = 4 (paper section 3.1)
KNOTS = np.array([0.0, 0.0, 0.0, 0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0, 1.0, 1.0, 1.0])  # clamped quasi-uniform knots [-]
DEFAULT_SPACING = 0.25  # x spacing of ReferencePath samples [m]
METRIC_POINTS = 601  # u points of the batched metrics (n - 1 divisible by 6: knots and u = 1/2 are nodes)

# control points are linear in (k1, k2, W): x_c = k1 * CONTROL_X_K1 + k2 * CONTROL_X_K2, y_c = W * CONTROL_Y
CONTROL_X_K1 = np.array([0.0, 0.5, 1.0, 1.0, 1.5, 2.0])
CONTROL_X_K2 = np.array([0.0, 0.0, 0.0, 1.0, 1.0, 1.0])
CONTROL_Y = np.array([0.0, 0.0, 0.0, 1.0, 1.0, 1.0])

for _a in (KNOTS, CONTROL_X_K1, CONTROL_X_K2, CONTROL_Y):
    _a.setflags(write=False)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class ReferencePath:
    """A lane-change path ``y(x)`` of the tractor rear-axle centre, sampled densely and uniformly in x.

    Outside ``[x[0], x[-1]]`` the path continues as straight lines ``y = y[0]`` (before) and
    ``y = y[-1]`` (after), with zero heading and curvature.

    Build it with :func:`bspline_path`, :meth:`from_xy` (arbitrary samples; derivatives from an
    interpolating spline) or :meth:`from_function` (analytic ``y, dy/dx, d2y/dx2``).
    Instances are immutable (read-only arrays) and compare by identity.
    """

    x: np.ndarray  # longitudinal position, strictly increasing [m]
    y: np.ndarray  # lateral position [m]
    heading: np.ndarray  # path heading relative to +x [rad]
    curvature: np.ndarray  # signed curvature, positive turning left [1/m]
    s: np.ndarray  # arc length from the start (s[0] = 0) [m]
    name: str = "path"
    params: dict[str, Any] = field(default_factory=dict)  # what made it (k1, k2, ratio, ...)

    def __post_init__(self) -> None:
        arrays = {}
        for attr in ("x", "y", "heading", "curvature", "s"):
            a = np.asarray(getattr(self, attr), dtype=float)
            if a.ndim != 1:
                raise InputError(f"ReferencePath.{attr} must be one-dimensional, got shape {a.shape}")
            if not np.all(np.isfinite(a)):
                raise InputError(f"ReferencePath.{attr} has non-finite values")
            arrays[attr] = a
        n = arrays["x"].size
        if n < 2:
            raise InputError("a ReferencePath needs at least two samples")
        for attr, a in arrays.items():
            if a.size != n:
                raise InputError(f"ReferencePath.{attr} has {a.size} samples, x has {n}")
        if np.any(np.diff(arrays["x"]) <= 0.0):
            raise InputError("ReferencePath.x must be strictly increasing")
        if np.any(np.diff(arrays["s"]) < 0.0):
            raise InputError("ReferencePath.s (arc length) must be non-decreasing")
        for attr, a in arrays.items():
            object.__setattr__(self, attr, _readonly(a))
        object.__setattr__(self, "params", dict(self.params))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_function(
        cls,
        x: np.ndarray,
        y: np.ndarray,
        dy_dx: np.ndarray,
        d2y_dx2: np.ndarray,
        name: str = "path",
        params: dict[str, Any] | None = None,
    ) -> "ReferencePath":
        """Build a path from exact samples of ``y(x)`` and its first two derivatives.

        Heading ``atan(y')``, curvature ``y'' / (1 + y'^2)^(3/2)``, arc length the cumulative
        Simpson integral of ``sqrt(1 + y'^2)`` (trapezoidal for fewer than three samples).

        Parameters
        ----------
        x : array_like
            Strictly increasing sample positions [m] (uniform spacing recommended).
        y, dy_dx, d2y_dx2 : array_like
            ``y`` [m], ``dy/dx`` [-] and ``d2y/dx2`` [1/m] at ``x``.
        name : str
            Name of the generator (``"sigmoid"``, ``"quintic"``, ...).
        params : dict, optional
            What made the path (recorded with it).

        Returns
        -------
        ReferencePath
        """
        x = np.asarray(x, dtype=float)
        dy = np.asarray(dy_dx, dtype=float)
        ddy = np.asarray(d2y_dx2, dtype=float)
        ds_dx = np.sqrt(1.0 + dy * dy)
        return cls(
            x=x,
            y=np.asarray(y, dtype=float),
            heading=np.arctan(dy),
            curvature=ddy / ds_dx**3,
            s=_cumulative_integral(ds_dx, x),
            name=name,
            params=dict(params or {}),
        )

    @classmethod
    def from_xy(
        cls,
        x: np.ndarray,
        y: np.ndarray,
        name: str = "path",
        params: dict[str, Any] | None = None,
        spacing: float | None = None,
    ) -> "ReferencePath":
        """Build a path from samples ``(x, y)`` of an arbitrary ``y(x)``.

        Heading, curvature and arc length come from the interpolating quintic spline through
        the samples (continuous curvature and curvature rate, so a smooth path keeps a smooth
        curvature). Meant for smooth samples: an interpolating spline follows noise, so
        smooth noisy data first. For exact derivatives use :meth:`from_function`.

        Parameters
        ----------
        x, y : array_like
            Samples [m]; ``x`` strictly increasing, at least 6 samples.
        name : str
            Name of the path.
        params : dict, optional
            What made the path.
        spacing : float, optional
            If given, resample the spline uniformly in x with (at most) this spacing [m];
            otherwise keep the given sample positions.

        Returns
        -------
        ReferencePath
        """
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if x.ndim != 1 or x.shape != y.shape:
            raise InputError(f"x and y must be one-dimensional of equal length, got {x.shape} and {y.shape}")
        if x.size < 6:
            raise InputError(f"ReferencePath.from_xy needs at least 6 samples, got {x.size}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise InputError("x and y must be finite")
        if np.any(np.diff(x) <= 0.0):
            raise InputError("x must be strictly increasing")
        spline = make_interp_spline(x, y, k=5)
        if spacing is not None:
            x = uniform_x_grid(float(x[0]), float(x[-1]), spacing)
        return cls.from_function(x, spline(x), spline(x, 1), spline(x, 2), name=name, params=params)

    # ------------------------------------------------------------------ evaluation
    def y_at(self, x: np.ndarray | float) -> np.ndarray | float:
        """Lateral position at ``x`` [m]; straight lines ``y = y_start`` / ``y_end`` outside the path.

        Cubic Hermite interpolation between samples with the sampled slopes ``tan(heading)``:
        C1-continuous; at 0.25 m spacing the error on the sharpest cluster path (ratio 100,
        13.6 m long) is 2e-6 m, against 1.2e-3 m for linear interpolation.
        """
        return self._hermite(x, 0)

    def heading_at(self, x: np.ndarray | float) -> np.ndarray | float:
        """Heading at ``x`` [rad]; 0 outside the path.

        Cubic Hermite between samples with the slopes ``d(heading)/dx = curvature / cos(heading)``.
        """
        return self._hermite(x, 1)

    def curvature_at(self, x: np.ndarray | float) -> np.ndarray | float:
        """Signed curvature at ``x`` [1/m]; linear between samples, 0 outside the path."""
        if isinstance(x, (float, int)):
            xs, _, _, ks, _ = self._lists
            x = float(x)
            if x < xs[0] or x > xs[-1]:
                return 0.0
            i = min(bisect.bisect_right(xs, x) - 1, len(xs) - 2)
            t = (x - xs[i]) / (xs[i + 1] - xs[i])
            return ks[i] + t * (ks[i + 1] - ks[i])
        xq = np.asarray(x, dtype=float)
        out = np.interp(xq, self.x, self.curvature, left=0.0, right=0.0)
        return out if out.ndim else float(out)

    def s_at(self, x: np.ndarray | float) -> np.ndarray | float:
        """Arc length from the path start at ``x`` [m]; negative before the start, straight lines outside."""
        xq = np.asarray(x, dtype=float)
        out = np.interp(xq, self.x, self.s)
        out = np.where(xq < self.x[0], xq - self.x[0], np.where(xq > self.x[-1], self.s[-1] + (xq - self.x[-1]), out))
        return out if out.ndim else float(out)

    def _hermite(self, x: np.ndarray | float, which: int) -> np.ndarray | float:
        if which == 0:
            values, slopes, left, right = self.y, self._dy_dx, self.y[0], self.y[-1]
        else:
            values, slopes, left, right = self.heading, self._dpsi_dx, 0.0, 0.0
        if isinstance(x, (float, int)):
            # the SUMO loop asks for one point per step: plain floats are ~20x faster than numpy
            xs, ys, ms, _, ps = self._lists
            vs, ds = (ys, ms) if which == 0 else (self._heading_list, ps)
            x = float(x)
            if x < xs[0]:
                return float(left)
            if x > xs[-1]:
                return float(right)
            i = min(bisect.bisect_right(xs, x) - 1, len(xs) - 2)
            h = xs[i + 1] - xs[i]
            t = (x - xs[i]) / h
            t2 = t * t
            t3 = t2 * t
            return (2 * t3 - 3 * t2 + 1) * vs[i] + (t3 - 2 * t2 + t) * ds[i] * h + (-2 * t3 + 3 * t2) * vs[i + 1] + (t3 - t2) * ds[i + 1] * h
        xq = np.asarray(x, dtype=float)
        x0, x1 = self.x[0], self.x[-1]
        xc = np.clip(xq, x0, x1)
        i = np.clip(np.searchsorted(self.x, xc, side="right") - 1, 0, self.x.size - 2)
        h = self.x[i + 1] - self.x[i]
        t = (xc - self.x[i]) / h
        t2 = t * t
        t3 = t2 * t
        out = (
            (2 * t3 - 3 * t2 + 1) * values[i]
            + (t3 - 2 * t2 + t) * slopes[i] * h
            + (-2 * t3 + 3 * t2) * values[i + 1]
            + (t3 - t2) * slopes[i + 1] * h
        )
        out = np.where(xq < x0, left, np.where(xq > x1, right, out))
        return out if out.ndim else float(out)

    @functools.cached_property
    def _dy_dx(self) -> np.ndarray:
        return np.tan(self.heading)

    @functools.cached_property
    def _dpsi_dx(self) -> np.ndarray:
        return self.curvature / np.cos(self.heading)

    @functools.cached_property
    def _heading_list(self) -> list[float]:
        return self.heading.tolist()

    @functools.cached_property
    def _lists(self) -> tuple[list[float], list[float], list[float], list[float], list[float]]:
        return self.x.tolist(), self.y.tolist(), self._dy_dx.tolist(), self.curvature.tolist(), self._dpsi_dx.tolist()

    # ------------------------------------------------------------------ summary figures
    @property
    def length(self) -> float:
        """Arc length of the path [m]."""
        return float(self.s[-1] - self.s[0])

    @property
    def x_length(self) -> float:
        """Longitudinal extent ``x_end - x_start`` [m]."""
        return float(self.x[-1] - self.x[0])

    @property
    def lateral_offset(self) -> float:
        """Lateral displacement ``y_end - y_start`` [m] (positive = to the left)."""
        return float(self.y[-1] - self.y[0])

    @property
    def mean_abs_curvature(self) -> float:
        """x-average of ``|curvature|`` over the path, ``(1/x_length) * integral |kappa| dx`` [1/m]."""
        return float(np.trapezoid(np.abs(self.curvature), self.x) / self.x_length)

    @property
    def max_abs_curvature(self) -> float:
        """Largest ``|curvature|`` on the samples [1/m]."""
        return float(np.max(np.abs(self.curvature)))

    @property
    def start(self) -> tuple[float, float]:
        """``(x, y)`` of the first sample [m]."""
        return float(self.x[0]), float(self.y[0])

    @property
    def end(self) -> tuple[float, float]:
        """``(x, y)`` of the last sample [m]."""
        return float(self.x[-1]), float(self.y[-1])

    def translated(self, dx: float, dy: float) -> "ReferencePath":
        """Return a copy moved so that it starts at ``(dx, dy)`` (shape, heading, curvature unchanged)."""
        return ReferencePath(
            x=self.x - self.x[0] + float(dx),
            y=self.y - self.y[0] + float(dy),
            heading=self.heading,
            curvature=self.curvature,
            s=self.s,
            name=self.name,
            params=self.params,
        )

    def mirrored(self) -> "ReferencePath":
        """Return the mirror image about the start line ``y = y_start`` (a left change becomes a right one).

        Exact: ``y -> 2 y_start - y``, heading and curvature change sign, x and s unchanged;
        ``params`` gain ``"mirrored": True`` (toggled on a second mirroring).
        """
        params = dict(self.params)
        params["mirrored"] = not params.get("mirrored", False)
        return ReferencePath(
            x=self.x,
            y=2.0 * self.y[0] - self.y,
            heading=-self.heading,
            curvature=-self.curvature,
            s=self.s,
            name=self.name,
            params=params,
        )

    def summary(self) -> dict[str, Any]:
        """Plain-JSON summary (name, params, length, x-length, offset, mean/max |curvature|)."""
        return {
            "name": self.name,
            "params": dict(self.params),
            "length": self.length,
            "x_length": self.x_length,
            "lateral_offset": self.lateral_offset,
            "mean_abs_curvature": self.mean_abs_curvature,
            "max_abs_curvature": self.max_abs_curvature,
        }

    def __repr__(self) -> str:
        return (
            f"ReferencePath(name={self.name!r}, n={self.x.size}, x=[{self.x[0]:.3f}, {self.x[-1]:.3f}] m, "
            f"offset={self.lateral_offset:.3f} m, length={self.length:.3f} m, "
            f"mean|k|={self.mean_abs_curvature:.5f} 1/m, params={self.params})"
        )


# ---------------------------------------------------------------------- helpers
def uniform_x_grid(x0: float, x1: float, spacing: float) -> np.ndarray:
    """Uniform samples from ``x0`` to ``x1`` (both included) with spacing at most ``spacing`` [m] (>= 3 samples)."""
    if not (spacing > 0.0 and np.isfinite(spacing)):
        raise InputError(f"spacing must be positive, got {spacing}")
    n = max(int(np.ceil((x1 - x0) / spacing - 1e-9)), 2) + 1
    return np.linspace(x0, x1, n)


def _cumulative_integral(f: np.ndarray, x: np.ndarray) -> np.ndarray:
    if x.size >= 3:
        from scipy.integrate import cumulative_simpson  # scipy.integrate costs 0.3 s to import; only cluster builds need it

        return np.concatenate(([0.0], cumulative_simpson(f, x=x)))
    return np.concatenate(([0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(x))))


_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(8)


def _arc_length_u(dcurve: BSpline, u: np.ndarray) -> np.ndarray:
    """Cumulative arc length at the parameters ``u`` (8-point Gauss-Legendre per sample interval).

    Integrating in u rather than x stays exact for steep paths (short k1, where ds/dx is
    large between coarse x samples); |P'(u)| is smooth inside each interval (C1 across knots).
    """
    a, b = u[:-1], u[1:]
    half = 0.5 * (b - a)
    nodes = (0.5 * (a + b))[:, None] + half[:, None] * _GAUSS_NODES[None, :]
    speed = np.linalg.norm(dcurve(nodes.ravel()), axis=-1).reshape(nodes.shape)
    return np.concatenate(([0.0], np.cumsum(half * (speed @ _GAUSS_WEIGHTS))))


def _check_k(k1: float, k2: float, lateral_offset: float) -> tuple[float, float, float]:
    k1, k2, w = float(k1), float(k2), float(lateral_offset)
    if not (np.isfinite(k1) and k1 > 0.0):
        raise InputError(f"k1 must be positive and finite, got {k1}")
    if not (np.isfinite(k2) and k2 >= 0.0):
        raise InputError(f"k2 must be non-negative and finite, got {k2}")
    if not np.isfinite(w):
        raise InputError(f"lateral_offset must be finite, got {w}")
    return k1, k2, w


# ---------------------------------------------------------------------- the paper's B-spline
def control_points(k1: float, k2: float, lateral_offset: float = LANE_WIDTH) -> np.ndarray:
    """The six control points A..F of the lane-change B-spline (paper figure 5).

    Parameters
    ----------
    k1 : float
        Longitudinal distance A -> C (= D -> F) [m], ``> 0``.
    k2 : float
        Longitudinal distance C -> D [m], ``>= 0``.
    lateral_offset : float
        Lateral distance between the lane centres, ``W`` [m] (negative = to the right).

    Returns
    -------
    numpy.ndarray
        Shape ``(6, 2)``: rows A, B, C, D, E, F; columns x, y [m].
    """
    k1, k2, w = _check_k(k1, k2, lateral_offset)
    return np.column_stack((k1 * CONTROL_X_K1 + k2 * CONTROL_X_K2, w * CONTROL_Y))


def bspline_curve(k1: float, k2: float, lateral_offset: float = LANE_WIDTH) -> BSpline:
    """The lane-change curve ``P(u) = sum_i N_{i,4}(u) P_i``, ``u in [0, 1]`` (paper eq 8-9).

    Returns
    -------
    scipy.interpolate.BSpline
        Vector-valued (``P(u)`` has shape ``(..., 2)``), cubic, on :data:`KNOTS`.
    """
    return BSpline(KNOTS, control_points(k1, k2, lateral_offset), DEGREE, extrapolate=False)


@functools.lru_cache(maxsize=8)
def _basis(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    u = np.linspace(0.0, 1.0, n)
    eye = BSpline(KNOTS, np.eye(KNOTS.size - DEGREE - 1), DEGREE)
    mats = (u, eye(u), eye.derivative(1)(u), eye.derivative(2)(u))
    for m in mats:
        m.setflags(write=False)
    return mats


def basis_matrices(n: int = 601) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The B-spline basis and its u-derivatives on ``n`` points uniform in ``u`` (cached, read-only).

    ``P^(d)(u_j) = B_d[j] @ P`` for the control points ``P`` (shape ``(6, 2)``). With the
    control points linear in ``(k1, k2)``, ``x^(d)(u) = k1 * (B_d @ CONTROL_X_K1) +
    k2 * (B_d @ CONTROL_X_K2)`` and ``y^(d)(u) = W * (B_d @ CONTROL_Y)``.

    Parameters
    ----------
    n : int
        Number of points, ``u = linspace(0, 1, n)``. Use ``n - 1`` divisible by 3 so the
        knots 1/3 and 2/3 are grid points (the curvature rate jumps there).

    Returns
    -------
    u, B0, B1, B2 : numpy.ndarray
        ``u`` shape ``(n,)``; basis values and first/second derivatives, shape ``(n, 6)``.
    """
    if n < 4:
        raise InputError(f"need at least 4 basis points, got {n}")
    return _basis(int(n))


def _invert_x(curve: BSpline, dcurve: BSpline, x_target: np.ndarray) -> np.ndarray:
    """u with x(u) = x_target for the monotone x(u) of a lane-change B-spline."""
    u_dense = np.linspace(0.0, 1.0, 2049)
    x_dense = curve(u_dense)[:, 0]
    u = np.interp(x_target, x_dense, u_dense)
    for _ in range(8):
        step = (curve(u)[:, 0] - x_target) / dcurve(u)[:, 0]
        u = np.clip(u - step, 0.0, 1.0)
        if np.max(np.abs(step)) < 1e-14:
            break
    u[0], u[-1] = 0.0, 1.0
    return u


def bspline_path(
    k1: float,
    k2: float,
    lateral_offset: float = LANE_WIDTH,
    spacing: float = DEFAULT_SPACING,
    name: str = "bspline",
    params: dict[str, Any] | None = None,
) -> ReferencePath:
    """The paper's lane-change B-spline as a :class:`ReferencePath` in the canonical frame.

    Parameters
    ----------
    k1 : float
        Longitudinal distance A -> C (= D -> F) [m], ``> 0`` (paper eq 10: ``0 < k1 <= 20``).
    k2 : float
        Longitudinal distance C -> D [m], ``>= 0`` (paper eq 10: ``0 < k2 <= 50``).
    lateral_offset : float
        Target lane centre ``W`` [m]: +3.75 one lane to the left, -3.75 to the right.
    spacing : float
        Largest x spacing of the samples [m]; the samples are uniform in x from 0 to
        ``2 k1 + k2`` (so the spacing is ``x_length / ceil(x_length / spacing)``).
    name : str
        Name recorded on the path.
    params : dict, optional
        Extra entries for ``params`` (``k1``, ``k2``, ``lateral_offset`` are always recorded).

    Returns
    -------
    ReferencePath
        Samples of the rear-axle-centre path with analytic heading and curvature.

    Examples
    --------
    >>> p = bspline_path(15.0, 30.0)
    >>> round(p.x_length, 6), round(p.lateral_offset, 6)
    (60.0, 3.75)
    """
    k1, k2, w = _check_k(k1, k2, lateral_offset)
    curve = bspline_curve(k1, k2, w)
    d1 = curve.derivative(1)
    d2 = curve.derivative(2)
    x = uniform_x_grid(0.0, 2.0 * k1 + k2, spacing)
    u = _invert_x(curve, d1, x)
    p1 = d1(u)
    p2 = d2(u)
    xd, yd = p1[:, 0], p1[:, 1]
    xdd, ydd = p2[:, 0], p2[:, 1]
    speed2 = xd * xd + yd * yd
    y = curve(u)[:, 1]
    y[0], y[-1] = 0.0, w  # clamped ends are exact; remove rounding
    all_params = {"k1": k1, "k2": k2, "lateral_offset": w}
    all_params.update(params or {})
    return ReferencePath(
        x=x,
        y=y,
        heading=np.arctan2(yd, xd),
        curvature=(xd * ydd - yd * xdd) / (speed2 * np.sqrt(speed2)),
        s=_arc_length_u(d1, u),
        name=name,
        params=all_params,
    )



class BSplineMetrics(NamedTuple):
    """Geometry figures of a batch of lane-change B-splines (arrays of the broadcast shape of k1, k2)."""

    length: np.ndarray  # arc length [m]
    x_length: np.ndarray  # longitudinal extent 2 k1 + k2 [m]
    mean_abs_curvature: np.ndarray  # x-average of |curvature| [1/m]
    u_mean_abs_curvature: np.ndarray  # u-average of |curvature|, the PSO fitness term f2 (eq 16) [1/m]
    max_abs_curvature: np.ndarray  # largest |curvature| on the u grid [1/m]


_CHUNK_ELEMENTS = 1 << 20  # largest particles x points block of bspline_metrics (8 MB per temporary)


@functools.lru_cache(maxsize=8)
def _projections(n: int) -> tuple[np.ndarray, ...]:
    # x', x'', y', y'' per unit k1, k2 and W: the only work left per particle is two axpys
    _, _, b1, b2 = basis_matrices(n)
    return b1 @ CONTROL_X_K1, b1 @ CONTROL_X_K2, b2 @ CONTROL_X_K1, b2 @ CONTROL_X_K2, b1 @ CONTROL_Y, b2 @ CONTROL_Y


@functools.lru_cache(maxsize=8)
def _simpson_weights(n: int) -> np.ndarray:
    w = np.ones(n)
    w[1:-1:2] = 4.0
    w[2:-1:2] = 2.0
    w *= 1.0 / (3.0 * (n - 1))
    w.setflags(write=False)
    return w


def bspline_metrics(
    k1: np.ndarray | float,
    k2: np.ndarray | float,
    lateral_offset: float = LANE_WIDTH,
    n_points: int = METRIC_POINTS,
) -> BSplineMetrics:
    """Arc length and curvature figures of many lane-change B-splines at once (no Python loop).

    The quantities of the PSO fitness (eq 14-16), evaluated exactly from the basis matrices
    of :func:`basis_matrices` on ``n_points`` points uniform in u:

    * ``length = integral_0^1 |P'(u)| du``;
    * ``mean_abs_curvature = (1 / x_length) * integral_0^1 |kappa(u)| x'(u) du``, the x-average
      of ``|kappa|`` (the same quantity as :attr:`ReferencePath.mean_abs_curvature`, and the
      "average curvature of the path" of the paper's tables);
    * ``u_mean_abs_curvature = integral_0^1 |kappa(u)| du``, the u-average of ``|kappa|``: the
      limit of the paper's ``f2 = sum_i K_i / n`` (eq 16) over points ``P(u_i)`` uniform in the
      spline parameter. This is the curvature term of the PSO fitness (see :mod:`stplan.cluster`
      for why the x-average cannot be);
    * ``max_abs_curvature = max_j |kappa(u_j)|``.

    The integrals use composite Simpson weights. The integrands are smooth between the knots
    1/3, 2/3 and the inflection at u = 1/2 (the path is point-symmetric about its midpoint),
    and with ``(n_points - 1) % 6 == 0`` all of them are grid nodes, so the rule keeps its
    fourth order: at the default 601 points the figures agree with :func:`bspline_path` to
    about 1e-7 (relative).

    Parameters
    ----------
    k1, k2 : array_like
        Spline parameters [m] (broadcast together), ``k1 > 0``, ``k2 >= 0``.
    lateral_offset : float
        Lateral offset W [m].
    n_points : int
        Number of u points, ``(n_points - 1) % 6 == 0``.

    Returns
    -------
    BSplineMetrics
        Arrays of the broadcast shape of ``k1`` and ``k2``.
    """
    if (n_points - 1) % 6 != 0 or n_points < 7:
        raise InputError(f"n_points - 1 must be a positive multiple of 6, got {n_points}")
    k1, k2 = np.broadcast_arrays(np.asarray(k1, dtype=float), np.asarray(k2, dtype=float))
    shape = k1.shape
    k1 = k1.reshape(-1, 1)
    k2 = k2.reshape(-1, 1)
    chunk = max(1, _CHUNK_ELEMENTS // int(n_points))
    if k1.shape[0] > chunk:
        # bound the temporaries (a few arrays of rows x n_points) for large grids
        parts = [bspline_metrics(k1[i:i + chunk, 0], k2[i:i + chunk, 0], lateral_offset, n_points) for i in range(0, k1.shape[0], chunk)]
        return BSplineMetrics(*(np.concatenate(col).reshape(shape) for col in zip(*parts)))
    xd_a, xd_b, xdd_a, xdd_b, yd1, ydd1 = _projections(int(n_points))
    w = float(lateral_offset)
    xd = k1 * xd_a + k2 * xd_b
    xdd = k1 * xdd_a + k2 * xdd_b
    yd = w * yd1
    ydd = w * ydd1
    speed2 = xd * xd + yd * yd
    speed = np.sqrt(speed2)
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.abs(xd * ydd - yd * xdd) / (speed2 * speed)  # not speed**3: pow is ~50x slower
    weights = _simpson_weights(n_points)
    x_length = (2.0 * k1 + k2)[:, 0]
    length = speed @ weights
    with np.errstate(divide="ignore", invalid="ignore"):
        mean_k = (kappa * xd) @ weights / x_length
    return BSplineMetrics(
        length=length.reshape(shape),
        x_length=x_length.reshape(shape),
        mean_abs_curvature=mean_k.reshape(shape),
        u_mean_abs_curvature=(kappa @ weights).reshape(shape),
        max_abs_curvature=kappa.max(axis=1).reshape(shape),
    )
