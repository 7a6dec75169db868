"""Path-following driver: steers the tractor so that its rear-axle centre follows a reference path.

The lane-change paths describe the **tractor rear-axle centre** (drive-tandem centre). Two laws:

``law="lq_preview"`` (the default, :data:`DEFAULT_DRIVER`)
    Discrete linear-quadratic optimal preview control, the multi-point form of MacAdam's
    optimal preview (MacAdam 1980/81; Sharp & Valtetsiotis 2001): the driver's
    internal model is the linearisation of *this* vehicle model about straight running
    (:func:`linear_model`: finite differences of the kernel RHS, steering lag included), the
    previewed path is a shift register of lateral positions ``w_i = y_path(x_r + i u dt_c)``,
    ``i = 0..N`` (``preview_window_s`` = 3 s, ``dt_c = preview_step_s`` = 0.05 s), and the
    cost is ``sum (y_r - w_0)^2 + steer_weight * delta_cmd^2`` (``steer_weight`` = 1 m^2/rad^2).
    The Riccati solution gives ``delta_cmd = -Kx . x - sum_i Kw_i (w_i - y_r)``; gains are
    cached on a 5 t x 1 m/s grid of (payload, speed) and interpolated. The command is
    recomputed every ``control_period_s`` (5 ms, a 200 Hz digital controller) and held in
    between; it then passes the first-order steering lag ``tau_s`` = 0.15 s and the angle and
    rate limits (0.5 rad; 20 deg/s at the road wheels = 500 deg/s at the steering wheel).

``law="single_point"``
    Single-point preview (MacAdam's single-point limit, the MathWorks
    "Predictive Driver"): predict the tractor CG (``preview_origin_m`` = 3.57 m ahead of the
    rear axle) ``Tp`` = 1.0 s ahead along its velocity, take the normal distance ``e_p`` to the
    path and command ``delta_cmd = 2 e_p / (G(u) Tp^2)`` with ``G`` the model's steady-state
    a_y/delta (:func:`gain_table`, 0.5 deg steady turns per payload and speed).

On a road (``stplan.road.RoadReference``; a path's x is the station, its y the offset) both
laws work in the local frame of the road at the rear axle's projection: the heading state is
relative to the road tangent and the previewed points are the mapped path's local ordinates,
so relative headings stay small where the linear model holds; the LQ law adds the curvature
feed-forward ``kappa (c1 + c2 |kappa|)`` (:func:`curvature_feedforward`; ``c2`` per run by
:mod:`stplan.vehicle.simulate`), read :data:`FEEDFORWARD_LEAD_S` ahead, and acts on the
deviation from steady cornering. On a straight road nothing changes
(docs/roll_model.md#driver-on-curved-roads).

Why the LQ law is the default: the single-point law cannot be damped for the whole payload
range with one setting. Predicting the rear axle itself weaves (it only follows the yaw);
predicting the CG is well damped empty (0.05 m residual 4 s after a 4-s lane change at
100 km/h) but at 40 t the combination's slow yaw response leaves a
0.2-0.3 m weave after the manoeuvre whose overshoot, not the manoeuvre, sets LTR_max (0.77
instead of 0.62 on the gentlest cluster path). Longer Tp damps it but cuts corners and
under-reports LTR. The LQ law knows the vehicle's dynamics, tracks within a few
centimetres at 0-40 t and 50-110 km/h without residual weave, and is what an automated
truck's path-following controller is. LTR therefore reflects the path, which is what the
planner comparisons need. Driver settings change LTR by tens of per cent: keep
:data:`DEFAULT_DRIVER` for every planner compared; it enters :data:`MODEL_HASH`. See
docs/roll_model.md#steering-and-driver and docs/paper_readings.md#r22-driver.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

try:  # comes with scikit-learn; only a speed-up
    from threadpoolctl import threadpool_limits
except ImportError:  # pragma: no cover
    import contextlib

    def threadpool_limits(_n):
        return contextlib.nullcontext()

from stplan.errors import InputError
from stplan.vehicle import _kernels as K
from stplan.vehicle.dynamics import steady_turn
from stplan.vehicle.params import Geometry, make_params

__all__ = [
    "DriverConfig",
    "DEFAULT_DRIVER",
    "LAWS",
    "GAIN_SPEEDS",
    "GAIN_DELTA",
    "GAIN_MU",
    "gain_table",
    "steady_gain",
    "linear_model",
    "lq_gains",
    "curvature_feedforward",
    "FEEDFORWARD_LEAD_S",
    "pack_driver",
    "driver_vector",
]

GAIN_SPEEDS = np.arange(2.0, 46.0, 1.0)  # speed grid of the gain table [m/s]
GAIN_DELTA = math.radians(0.5)  # road-wheel angle of the gain turns [rad]
GAIN_MU = 1.0  # friction of the gain turns [-]; the initial cornering stiffness does not depend on mu
LAWS = ("lq_preview", "single_point")
LQ_PAYLOAD_STEP = 5_000.0  # payload grid of the LQ gains (bilinear interpolation) [kg]
# the curvature feed-forward reads the road this far ahead of the rear axle [s of travel]
# (docs/roll_model.md#driver-on-curved-roads)
FEEDFORWARD_LEAD_S = 0.5
LQ_SPEED_STEP = 1.0  # speed grid of the LQ gains [m/s]
#: payload-CG nodes of the LQ and feed-forward gains [m] (linear between them; tests/stplan/vehicle/test_driver.py
#: bounds the interpolation error)
LQ_CG_NODES = np.round(np.arange(1.3, 2.6 + 1e-9, 0.1), 6)


@dataclass(frozen=True)
class DriverConfig:
    """Path-following driver. One fixed default (:data:`DEFAULT_DRIVER`) for every planner.

    ``law="lq_preview"`` (default): discrete LQ optimal preview (MacAdam; Sharp & Valtetsiotis)
    on this model's own linearisation; ``law="single_point"``: single-point preview
    (docs/roll_model.md#steering-and-driver).
    """

    preview_time_s: float = 1.0  # single_point: preview time Tp [s]
    steer_lag_s: float = 0.15  # first-order steering lag tau_s [s]
    max_steer_rad: float = 0.5  # road-wheel angle limit [rad]
    max_steer_rate_rad_s: float = math.radians(20.0)  # road-wheel rate limit [rad/s]
    law: str = "lq_preview"  # "lq_preview" or "single_point"
    preview_window_s: float = 3.0  # lq_preview: length of the previewed path [s]
    preview_step_s: float = 0.05  # lq_preview: controller sample time = spacing of the preview points [s]
    steer_weight: float = 1.0  # lq_preview: weight of delta_cmd^2 [1/rad^2] against cross-track^2 [1/m^2]
    control_period_s: float = 0.005  # lq_preview: the command is recomputed at this period (held between) [s]
    preview_origin_m: float = 3.57  # single_point: predicted point ahead of the rear-axle centre (tractor CG) [m]

    def __post_init__(self):
        if self.law not in LAWS:
            raise InputError(f"DriverConfig.law must be one of {', '.join(LAWS)}, got {self.law!r}")
        if not (isinstance(self.preview_origin_m, (int, float)) and math.isfinite(self.preview_origin_m)):
            raise InputError(f"DriverConfig.preview_origin_m must be a finite number, got {self.preview_origin_m!r}")
        for name in ("preview_time_s", "steer_lag_s", "max_steer_rad", "max_steer_rate_rad_s",
                     "preview_window_s", "preview_step_s", "steer_weight", "control_period_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"DriverConfig.{name} must be a positive number, got {v!r}")
        if self.preview_window_s < 2 * self.preview_step_s:
            raise InputError("DriverConfig.preview_window_s must cover at least two preview steps")

    @property
    def n_preview(self) -> int:
        """Number of preview points of the LQ law (current position included)."""
        return int(round(self.preview_window_s / self.preview_step_s)) + 1


DEFAULT_DRIVER = DriverConfig()


@functools.lru_cache(maxsize=256)
def _gain_table_cached(payload_kg: float, geometry: Geometry, payload_cg_m: float | None = None) -> np.ndarray:
    params = make_params(payload_kg, geometry, payload_cg_m)
    gains = np.empty(GAIN_SPEEDS.size)
    guess = None
    for k, u in enumerate(GAIN_SPEEDS):
        sol = steady_turn(params, GAIN_DELTA, float(u), GAIN_MU, guess=guess)
        guess = sol["x"]
        gains[k] = sol["ay"] / GAIN_DELTA
    gains.setflags(write=False)
    return gains


def _cg_key(payload_kg: float, payload_cg_m: float | None) -> float | None:
    """Cache key of the payload CG: None for the default rule or without payload."""
    return None if payload_cg_m is None or float(payload_kg) <= 0.0 else float(payload_cg_m)


def gain_table(payload_kg: float, geometry: Geometry | None = None, payload_cg_m: float | None = None) -> np.ndarray:
    """Steady-state gain a_y/delta [(m/s^2)/rad] of the model at ``GAIN_SPEEDS`` for a payload (cached)."""
    return _gain_table_cached(float(payload_kg), geometry or Geometry(), _cg_key(payload_kg, payload_cg_m))


def steady_gain(speed: float, payload_kg: float, geometry: Geometry | None = None, payload_cg_m: float | None = None) -> float:
    """Steady-state gain a_y/delta at one speed [(m/s^2)/rad] (interpolated in the cached table)."""
    return float(np.interp(speed, GAIN_SPEEDS, gain_table(payload_kg, geometry, payload_cg_m)))


def linear_model(params, speed: float, steer_lag_s: float, mu: float = GAIN_MU) -> tuple[np.ndarray, np.ndarray]:
    """Linearisation of the model about straight running, for the LQ driver.

    States ``[y_r, psi, LQ states after psi]`` = ``[y_r, psi, gamma, v1, r1, r2, phi1, dphi1,
    phi2, dphi2, delta, phi_u (5), dphi_u (5), zeta (5)]`` (``y_r`` the rear-axle centre's
    lateral position), input ``delta_cmd`` through the steering lag. The vehicle rows are
    central finite differences of the model's own right-hand side
    (:func:`stplan.vehicle.linear.linearise`).

    Returns
    -------
    A : ndarray (26, 26), B : ndarray (26,)
    """
    from stplan.vehicle.linear import jacobian  # noqa: PLC0415 - linear imports this module's neighbours

    u = float(speed)
    cols = list(K.LQ_STATES[1:])  # gamma .. zeta, with delta among them
    jac = jacobian(params, u, mu)  # d(dy)/d(y) at straight running, all NS states, and d(dy)/d(delta)
    n = 2 + len(cols)
    a = np.zeros((n, n))
    b = np.zeros(n)
    # y_r' = u psi + v1 + x_rear r1 ; psi' = r1
    a[0, 1] = u
    a[0, 2 + cols.index(K.S_V1)] = 1.0
    a[0, 2 + cols.index(K.S_R1)] = params.x_rear
    a[1, 2 + cols.index(K.S_R1)] = 1.0
    for ri, row in enumerate(cols):
        if row == K.S_DEL:
            continue
        for ci, col in enumerate(cols):
            a[2 + ri, 2 + ci] = jac[row, col] if col != K.S_DEL else jac[row, K.NS]
    idel = 2 + cols.index(K.S_DEL)
    a[idel, idel] = -1.0 / steer_lag_s
    b[idel] = 1.0 / steer_lag_s
    return a, b


@functools.lru_cache(maxsize=16384)
def _lq_node(payload_kg: float, speed: float, steer_lag_s: float, window_s: float, step_s: float, weight: float,
             geometry: Geometry, payload_cg_m: float | None = None) -> np.ndarray:
    """LQ preview gains ``[Kx (NKX), Kw (n_preview)]`` at one (payload, speed) node."""
    a, b = linear_model(make_params(payload_kg, geometry, _cg_key(payload_kg, payload_cg_m)), speed, steer_lag_s)
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = a * step_s
    m[:n, n] = b * step_s
    e = sla.expm(m)
    phi, gam = e[:n, :n], e[:n, n]
    npv = int(round(window_s / step_s)) + 1
    na = n + npv
    # augmented state [x, w_0 .. w_N]: the previewed path positions shift one step per sample
    pa = np.zeros((na, na))
    pa[:n, :n] = phi
    for i in range(npv - 1):
        pa[n + i, n + i + 1] = 1.0
    ga = np.zeros((na, 1))
    ga[:n, 0] = gam
    c = np.zeros((1, na))
    c[0, 0] = 1.0
    c[0, n] = -1.0  # cross-track error e = y_r - w_0
    q = c.T @ c
    r = np.array([[weight]])
    with threadpool_limits(1):  # small matrices: BLAS threads only add overhead (5x here)
        p = sla.solve_discrete_are(pa, ga, q, r)
    k = np.linalg.solve(r + ga.T @ p @ ga, ga.T @ p @ pa)[0]
    # kernel order: LQ_STATES (psi .. zeta, as linear_model after y_r); then Kw.
    # y_r is not used: the law is applied to (w_i - y_r), exact when K_y + sum(Kw) = 0, which the
    # shift invariance of the problem gives up to the far end of the window.
    out = np.concatenate([k[1:n], k[n:]])
    out.setflags(write=False)
    return out


def _bilinear(node, payload_kg: float, speed: float, payload_cg_m: float | None):
    """Interpolation of ``node(payload, speed, cg_key)``: bilinear in the (5 t x 1 m/s) grid, and with a
    payload CG inside the CG grid (:data:`LQ_CG_NODES`) linear between its two nearest CG nodes too.

    A CG outside the grid is a node of its own. Without the CG grid every payload CG of a batch
    (a dataset draws one per run) was four Riccati solutions of its own, 0.1 s each, which took
    15 times longer than the simulation.
    """
    if payload_cg_m is None or not LQ_CG_NODES[0] <= payload_cg_m <= LQ_CG_NODES[-1]:
        return _bilinear_at(node, payload_kg, speed, payload_cg_m)
    c = float(payload_cg_m)
    k = min(int(np.searchsorted(LQ_CG_NODES, c, side="right")) - 1, LQ_CG_NODES.size - 2)
    c0, c1 = float(LQ_CG_NODES[k]), float(LQ_CG_NODES[k + 1])
    w = (c - c0) / (c1 - c0)
    out = 0.0
    for cc, wc in ((c0, 1.0 - w), (c1, w)):
        if wc != 0.0:
            out = out + wc * _bilinear_at(node, payload_kg, speed, cc)
    return out


def _bilinear_at(node, payload_kg: float, speed: float, payload_cg_m: float | None):
    """Bilinear interpolation of ``node(payload, speed, cg_key)`` in the (5 t x 1 m/s) grid."""
    mp = min(max(float(payload_kg), 0.0), 40_000.0)
    u = min(max(float(speed), GAIN_SPEEDS[0]), GAIN_SPEEDS[-1])
    p0 = math.floor(mp / LQ_PAYLOAD_STEP) * LQ_PAYLOAD_STEP
    u0 = math.floor(u / LQ_SPEED_STEP) * LQ_SPEED_STEP
    wp = (mp - p0) / LQ_PAYLOAD_STEP
    wu = (u - u0) / LQ_SPEED_STEP
    out = 0.0
    for pp, w1 in ((p0, 1.0 - wp), (min(p0 + LQ_PAYLOAD_STEP, 40_000.0), wp)):
        if w1 == 0.0:
            continue
        for uu, w2 in ((u0, 1.0 - wu), (u0 + LQ_SPEED_STEP, wu)):
            if w2 == 0.0:
                continue
            out = out + w1 * w2 * node(pp, uu, _cg_key(pp, payload_cg_m))
    return out


@functools.lru_cache(maxsize=16384)
def _ff_node(payload_kg: float, speed: float, steer_lag_s: float, window_s: float, step_s: float, weight: float,
             geometry: Geometry, payload_cg_m: float | None = None) -> float:
    """Curvature feed-forward gain [rad per 1/m] at one (payload, speed) node (see :func:`curvature_feedforward`)."""
    params = make_params(payload_kg, geometry, _cg_key(payload_kg, payload_cg_m))
    a, b = linear_model(params, speed, steer_lag_s)
    cols = list(K.LQ_STATES[1:])
    x = np.linalg.solve(a[2:, 2:], -b[2:])  # steady state per rad of delta_cmd (gamma .. zeta, delta = 1)
    u = float(speed)
    per_kappa = u / x[cols.index(K.S_R1)]  # steady turn: r1 = u kappa
    x = x * per_kappa
    # heading of the tractor relative to the path tangent at the rear axle: y_r' = u psi + v1 + x_r r1 = 0
    psi = -(x[cols.index(K.S_V1)] + params.x_rear * x[cols.index(K.S_R1)]) / u
    k = _lq_node(payload_kg, speed, steer_lag_s, window_s, step_s, weight, geometry, payload_cg_m)
    xi = np.arange(k.size - K.NKX) * u * step_s  # preview abscissae; the path's ordinates there: kappa xi^2 / 2
    return float(per_kappa + k[0] * psi + k[1:K.NKX] @ x + k[K.NKX:] @ (0.5 * xi * xi))


def curvature_feedforward(payload_kg: float, speed: float, driver: DriverConfig = DEFAULT_DRIVER,
                          geometry: Geometry | None = None, payload_cg_m: float | None = None) -> float:
    """Curvature feed-forward gain ``c_ff`` of the LQ driver [rad per 1/m of path curvature].

    The LQ cost penalises ``delta_cmd^2``, so on a constant curve of curvature kappa the LQ law
    alone settles with an offset. With ``delta_cmd = LQ(x, w) + c_ff kappa`` the steady turn
    that tracks the curve exactly (in the driver's linear model: the states ``x_ss kappa``, the
    previewed path ``w_i = kappa xi_i^2 / 2`` in the local frame, the steer ``delta_ss kappa``)
    is an equilibrium: ``c_ff = delta_ss + Kx . x_ss + sum_i Kw_i xi_i^2 / 2``. The LQ law then
    acts on the deviation from it; on a straight road nothing changes. Interpolated like
    :func:`lq_gains`.
    """
    geo = geometry or Geometry()
    key = (driver.steer_lag_s, driver.preview_window_s, driver.preview_step_s, driver.steer_weight, geo)
    return float(_bilinear(lambda pp, uu, cg: _ff_node(pp, uu, *key, cg), payload_kg, speed, payload_cg_m))


def lq_gains(payload_kg: float, speed: float, driver: DriverConfig = DEFAULT_DRIVER, geometry: Geometry | None = None,
             payload_cg_m: float | None = None) -> np.ndarray:
    """LQ preview gains at (payload, speed): bilinear in the cached node grid (5 t x 1 m/s).

    With ``payload_cg_m`` every payload node carries its payload at that CG height.

    The gains of a driver are those of its internal model; interpolating them between nearby
    payloads and speeds is what a driver adapting to the vehicle does, and keeps a batch over
    many payloads and speeds from solving one Riccati equation per run.
    """
    geo = geometry or Geometry()
    key = (driver.steer_lag_s, driver.preview_window_s, driver.preview_step_s, driver.steer_weight, geo)
    return np.asarray(_bilinear(lambda pp, uu, cg: _lq_node(pp, uu, *key, cg), payload_kg, speed, payload_cg_m), dtype=float)


def pack_driver(driver: DriverConfig) -> np.ndarray:
    """Driver parameter vector for the kernels."""
    d = np.zeros(K.ND)
    d[K.D_TP] = driver.preview_time_s
    d[K.D_TAU] = driver.steer_lag_s
    d[K.D_MAXD] = driver.max_steer_rad
    d[K.D_MAXR] = driver.max_steer_rate_rad_s
    d[K.D_GV0] = GAIN_SPEEDS[0]
    d[K.D_GDV] = GAIN_SPEEDS[1] - GAIN_SPEEDS[0]
    d[K.D_XP] = driver.preview_origin_m
    d[K.D_LAW] = 1.0 if driver.law == "lq_preview" else 0.0
    d[K.D_DTC] = driver.preview_step_s
    d[K.D_NW] = driver.n_preview
    d[K.D_NG] = GAIN_SPEEDS.size
    d[K.D_TCTRL] = driver.control_period_s
    d[K.D_FFT] = FEEDFORWARD_LEAD_S
    # the road: the x axis (D_RS0, D_RDS, D_RN, D_RFLAT); the simulation fills in the run's road
    d[K.D_RDS] = 1.0
    d[K.D_RN] = 2.0
    d[K.D_RFLAT] = 1.0
    return d


def driver_vector(payload_kg: float, speed: float, driver: DriverConfig = DEFAULT_DRIVER,
                  payload_cg_m: float | None = None) -> np.ndarray:
    """The kernel's per-run gain vector: steady-gain table, then (lq_preview) the LQ gains and the curvature
    feed-forward gains ``(c1, c2)`` at ``speed`` (``c2`` = 0 here: the simulation sets it per run, see
    :func:`stplan.vehicle.simulate`)."""
    if driver.law != "lq_preview":
        # the single-point law needs the steady gain (44 steady turns per new payload, cached)
        return np.concatenate([np.asarray(gain_table(payload_kg, payload_cg_m=payload_cg_m)), np.zeros(K.NKX + driver.n_preview + K.NFF)])
    return np.concatenate([np.zeros(GAIN_SPEEDS.size), lq_gains(payload_kg, speed, driver, payload_cg_m=payload_cg_m),
                           [curvature_feedforward(payload_kg, speed, driver, payload_cg_m=payload_cg_m), 0.0]])
