"""Closed-loop and open-loop runs of the yaw-roll model: batched (:func:`simulate_lane_changes`) and one
vehicle at a time for the SUMO loop (:class:`TruckModel`).

Numerics: classical fixed-step RK4, :data:`DT` = 5 ms. The fastest modes are the axles' roll on
their tyre springs (12-18 Hz, damping ratio 0.35-0.6; omega dt <= 0.56, well inside RK4's
stability region) and the tyre relaxation (u / sigma <= 56 1/s at 45 m/s). Halving the step
changes LTR_max by less than 1e-4 (tests; measured values in docs/roll_model_fidelity.md). The steering
actuator (first-order lag, angle and rate limits) is a state of the ODE; the default LQ driver
is a 200 Hz digital controller whose command is held over each 5-ms step (the single-point
law is evaluated continuously inside the RHS).

Start of a lane-change run: the tractor rear-axle centre starts settled on the straight line
before the path (straight running is an exact equilibrium: zero slip, roll, articulation),
:func:`lead_in` = ``u * preview_time_s + START_GAP_M`` (1 s of travel + 10 m) before the path's
first point. The LQ driver previews 3 s, so it already sees the start of the path and begins
to steer at once, as it would have from further back: starting 30 or 60 m earlier changes
LTR_max by < 3e-4 (measured on the cluster paths at 70 and 100 km/h). Anyone who wants a run
to reproduce these numbers (the SUMO bridge) should place the path start ``lead_in(speed)``
ahead of the rear axle. The run lasts until the rear axle has passed the path's end and
:data:`SETTLE_S` (4 s) more, unless ``t_end`` is given.

Curved roads (``road=`` / ``road_curvature=``): a path's x is the station along the road's
reference line and its y the lateral offset from it. The run starts ``lead_in(speed)`` of
station before the path, settled in steady cornering at the path's curvature there (an
exact equilibrium of the closed loop with the driver's curvature feed-forward; a start from
straight running would add a transient the path did not cause, larger than the change's own
load transfer on a highway curve). The road tables the kernels read are built here
(:class:`_Road`); docs/roll_model.md#driver-on-curved-roads.

Terminal events end a run and are reported in ``status`` (never propagated as NaN):
``"rollover"`` (|LTR_total| >= 0.99 or trailer roll > 0.25 rad), ``"jackknife"`` (|gamma| > 30
deg), ``"diverged"`` (non-finite state, or the rear axle more than 3 m off the path: loss of
control; ``reason`` says which). Recorded samples after the event are NaN. A run that does not
end ``"ok"`` has ``ltr_max = 1``.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from stplan.boundary import TRACKING_LIMIT_M
from stplan.errors import InputError, SimulationError
from stplan.road import ROAD_SPACING, RoadReference
from stplan.vehicle import _kernels as K
from stplan.vehicle.driver import DEFAULT_DRIVER, DriverConfig, driver_vector, pack_driver
from stplan.vehicle.dynamics import pack, steady_cornering
from stplan.vehicle.params import AXLE_NAMES, DEFAULT_BRAKES, BrakeConfig, Geometry, VehicleParams, make_params

__all__ = [
    "DT",
    "START_GAP_M",
    "SETTLE_S",
    "STATUS_NAMES",
    "BatchResult",
    "simulate_lane_changes",
    "simulate_open_loop",
    "TruckModel",
    "TruckState",
    "pack_path",
    "lead_in",
    "MAX_ROAD_CURVATURE",
]

DT = 0.005  # integration step [s]
START_GAP_M = 10.0  # extra straight run-in before the preview point reaches the path [m]
SETTLE_S = 4.0  # time simulated after the rear axle passes the path's end [s]
PATH_SPACING = 0.25  # resampling spacing of paths given with non-uniform x [m]
MAX_ROAD_CURVATURE = 1.0 / 50.0  # tightest road curvature accepted (R = 50 m, as stplan.road) [1/m]
ROAD_MARGIN_M = 20.0  # road built before the start and after the end of what a run sees [m]
STATUS_NAMES = {K.ST_OK: "ok", K.ST_DIVERGED: "diverged", K.ST_ROLLOVER: "rollover",
                K.ST_JACKKNIFE: "jackknife", K.ST_OFFPATH: "diverged"}
REASONS = {K.ST_OK: "", K.ST_DIVERGED: "non-finite state", K.ST_ROLLOVER: "rollover",
           K.ST_JACKKNIFE: "articulation > 30 deg", K.ST_OFFPATH: "rear axle > 3 m off the path"}

# named channels of the recorded series: column of [state, aux]
_CH = {
    "x": K.S_X, "y": K.S_Y, "heading": K.S_PSI, "articulation": K.S_GAM, "v1": K.S_V1,
    "yaw_rate": K.S_R1, "yaw_rate_trailer": K.S_R2, "roll_tractor": K.S_PHI1, "roll_rate_tractor": K.S_DPHI1,
    "roll_trailer": K.S_PHI2, "roll_rate_trailer": K.S_DPHI2,
    "steer": K.NS + K.X_DEL, "steer_cmd": K.NS + K.X_DCMD,
    "ay_tractor": K.NS + K.X_AY1, "ay_trailer": K.NS + K.X_AY2,
    "ay_ref_tractor": K.NS + K.X_AYO1, "ay_ref_trailer": K.NS + K.X_AYO2,
    "ltr_tractor": K.NS + K.X_LTR1, "ltr_trailer": K.NS + K.X_LTR2, "ltr_total": K.NS + K.X_LTRT,
    "ltr_no_steer": K.NS + K.X_LTRNS, "utilisation": K.NS + K.X_UTIL,
    "hitch_fx": K.NS + K.X_FHX, "hitch_fy": K.NS + K.X_FHY, "preview_error": K.NS + K.X_EP,
    "cross_track": K.NS + K.X_XT, "station": K.NS + K.X_XL, "offset": K.NS + K.X_OFF, "speed_trailer": K.NS + K.X_U2,
    "speed": K.S_U, "accel": K.NS + K.X_AX, "brake_level": K.S_BRK, "brake_cmd": K.NS + K.X_PCMD,
    "drive_force": K.S_FD, "dfz_steer": K.S_DNF, "dfz_kingpin": K.S_DNK,
}
for _i, _n in enumerate(AXLE_NAMES):
    _CH[f"roll_axle_{_n}"] = K.S_PHIU + _i
    _CH[f"slip_{_n}"] = K.S_ZETA + _i  # relaxed tan(slip angle) of the axle [-]
    _CH[f"ltr_{_n}"] = K.NS + K.X_LTRA + _i
    _CH[f"fz_left_{_n}"] = K.NS + K.X_FZL + _i
    _CH[f"fz_right_{_n}"] = K.NS + K.X_FZR + _i
    _CH[f"fy_{_n}"] = K.NS + K.X_FY + _i
    _CH[f"fx_{_n}"] = K.NS + K.X_FX + _i  # axle longitudinal force, unit axes [N]
    _CH[f"util_{_n}"] = K.NS + K.X_UA + _i  # largest friction utilisation of the axle's sides [-]


def pack_path(path, spacing: float = PATH_SPACING) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Uniform-x samples ``(x0, dx, y, slope)`` of a :class:`~stplan.path.ReferencePath` for the kernels."""
    x = np.asarray(path.x, dtype=float)
    d = np.diff(x)
    if d.size and np.allclose(d, d[0], rtol=1e-9, atol=1e-12):
        y = np.asarray(path.y, dtype=float)
        slope = np.tan(np.asarray(path.heading, dtype=float))
        return float(x[0]), float(d[0]), y, slope
    n = max(int(math.ceil((x[-1] - x[0]) / spacing)) + 1, 2)
    xs = np.linspace(x[0], x[-1], n)
    return float(xs[0]), float(xs[1] - xs[0]), np.asarray(path.y_at(xs), float), np.tan(np.asarray(path.heading_at(xs), float))


def lead_in(speed: float, driver: DriverConfig = DEFAULT_DRIVER) -> float:
    """Run-in of :func:`simulate_lane_changes`: rear axle to path start at t = 0 [m] (of station on a road)."""
    return float(speed) * driver.preview_time_s + START_GAP_M


# ============================================================================ roads
@dataclass(frozen=True, eq=False)
class _Road:
    """A road as the kernels read it: the table ``(NR, samples)`` uniform in station, and its header."""

    table: np.ndarray  # rows K.R_X, R_Y (position [m]), R_C, R_S (tangent), R_K (curvature [1/m])
    s0: float  # station of the first sample [m]
    ds: float  # sample spacing [m]
    flat: bool  # zero curvature everywhere

    @property
    def n(self) -> int:
        return int(self.table.shape[1])

    @property
    def s_end(self) -> float:
        return self.s0 + self.ds * (self.n - 1)

    def into(self, drv: np.ndarray, station: float) -> None:
        """Write the header and the station hint of a run into its driver vector."""
        drv[K.D_RS0], drv[K.D_RDS], drv[K.D_RN] = self.s0, self.ds, float(self.n)
        drv[K.D_RFLAT] = 1.0 if self.flat else 0.0
        drv[K.D_SR] = station

    def pose(self, s: float, d: float) -> tuple[float, float, float, float]:
        """World ``(x, y)`` of the Frenet point ``(s, d)``, the road heading and curvature at ``s``."""
        cx, cy, c, sn, kap = K.road_point(float(s), self.flat, self.table, self.s0, self.ds, self.n)
        return cx - d * sn, cy + d * c, math.atan2(sn, c), kap

    def station_of(self, x: float, y: float) -> tuple[float, float]:
        """Station and offset of a world point (nearest sample, then Newton steps)."""
        i = int(np.argmin(np.hypot(self.table[K.R_X] - x, self.table[K.R_Y] - y)))
        return K.project(float(x), float(y), self.s0 + i * self.ds, self.table, self.s0, self.ds, self.n, 6)


def _straight_road(origin: tuple[float, float] = (0.0, 0.0), heading: float = 0.0) -> _Road:
    """The straight line through ``origin`` (station 0) along ``heading``: two samples, straight beyond."""
    c, sn = math.cos(heading), math.sin(heading)
    table = np.array([[origin[0], origin[0] + c], [origin[1], origin[1] + sn], [c, c], [sn, sn], [0.0, 0.0]])
    return _Road(table, 0.0, 1.0, True)


def _reference_road(road: RoadReference) -> _Road:
    """The kernels' table of a :class:`stplan.road.RoadReference`."""
    if not isinstance(road, RoadReference):
        raise InputError(f"road must be a stplan.road.RoadReference, got {type(road).__name__}")
    s0, ds, x, y, heading = road.packed()
    table = np.ascontiguousarray(np.stack([x, y, np.cos(heading), np.sin(heading), np.asarray(road.curvature, float)]))
    return _Road(table, float(s0), float(ds), bool(road.is_straight))


def _arc_road(curvature: float, s_from: float, s_to: float, origin: tuple[float, float] = (0.0, 0.0),
              heading: float = 0.0, ds: float = ROAD_SPACING) -> _Road:
    """The circle of signed ``curvature`` through ``origin`` along ``heading`` at station 0, from ``s_from`` to ``s_to``.

    Written in closed form (not integrated): a mirrored curvature gives the exactly mirrored line.
    """
    n = int(math.ceil((s_to - s_from) / ds)) + 1
    s = s_from + ds * np.arange(n)
    th = curvature * s
    xl, yl = np.sin(th) / curvature, (1.0 - np.cos(th)) / curvature
    c, sn = math.cos(heading), math.sin(heading)
    table = np.stack([origin[0] + c * xl - sn * yl, origin[1] + sn * xl + c * yl, np.cos(th + heading),
                      np.sin(th + heading), np.full(n, float(curvature))])
    return _Road(np.ascontiguousarray(table), float(s_from), float(ds), False)


def _check_curvature(kappa: np.ndarray) -> None:
    if np.any(np.abs(kappa) > MAX_ROAD_CURVATURE):
        raise InputError(f"road_curvature must be within +-{MAX_ROAD_CURVATURE:g} 1/m (radius >= "
                         f"{1 / MAX_ROAD_CURVATURE:g} m), got {np.abs(kappa).max():g} 1/m")


def _run_roads(road, road_curvature, n: int, s_lo: np.ndarray, s_hi: np.ndarray, x_end: np.ndarray):
    """The roads of a batch and each run's index into them.

    ``s_lo`` / ``s_hi``: the stations each run's rear axle starts at / its preview can reach;
    ``x_end``: where each path ends (a given road must reach it).
    """
    if road is not None and road_curvature is not None:
        raise InputError("give either road or road_curvature, not both")
    if road is None:
        kappa = _broadcast("road_curvature", 0.0 if road_curvature is None else road_curvature, n)
        _check_curvature(kappa)
        values, ridx = np.unique(kappa, return_inverse=True)
        lo, hi = float(s_lo.min()) - ROAD_MARGIN_M, float(s_hi.max()) + ROAD_MARGIN_M
        roads = [_straight_road() if k == 0.0 else _arc_road(float(k), lo, hi) for k in values]
        return roads, ridx.astype(np.int64)
    given = [road] * n if isinstance(road, RoadReference) else list(road)
    if len(given) != n:
        raise InputError(f"road: one RoadReference or one per run ({n}), got {len(given)}")
    ids, roads, ridx = {}, [], np.empty(n, dtype=np.int64)
    for i, r in enumerate(given):
        if id(r) not in ids:
            ids[id(r)] = len(roads)
            roads.append(_reference_road(r))
        ridx[i] = ids[id(r)]
        rt = roads[ridx[i]]
        if s_lo[i] < rt.s0 - 1e-9 or x_end[i] > rt.s_end + 1e-9:
            raise InputError(f"run {i}: the road (stations {rt.s0:g}-{rt.s_end:g} m) must cover the run-in and the path "
                             f"(stations {s_lo[i]:g}-{x_end[i]:g} m)")
    return roads, ridx


#: below this |curvature| [1/m] (a radius of 100,000 km) a reset is straight running: the steady turn's
#: lateral acceleration at 40 m/s is under 2e-5 m/s^2
STRAIGHT_CURVATURE = 1e-8


@functools.lru_cache(maxsize=1024)
def _cornering(payload_kg: float, payload_cg_m: float | None, speed: float, mu: float, curvature: float) -> np.ndarray | None:
    """The state vector (pose zero) of steady cornering on a path of ``curvature``, and beta_rear last;
    None where there is no steady turn (past the rollover or friction limit)."""
    p = make_params(payload_kg, payload_cg_m=payload_cg_m)
    try:
        st = steady_cornering(p, curvature, speed, mu)
    except SimulationError:
        return None
    y = np.zeros(K.NS + 1)
    y[K.S_V1], y[K.S_R1], y[K.S_R2], y[K.S_GAM] = st["v1"], st["r"], st["r"], st["gamma"]
    y[K.S_FD:K.NS] = st["longitudinal"]
    y[K.S_U] = speed
    y[K.S_PHI1], y[K.S_PHI2], y[K.S_DEL] = st["phi1"], st["phi2"], st["delta"]
    y[K.S_PHIU:K.S_PHIU + K.NAX] = st["phi_u"]
    y[K.S_ZETA:K.S_ZETA + K.NAX] = st["x"][10:15]
    y[K.NS] = st["beta_rear"]
    y.setflags(write=False)
    return y


def _broadcast(name, value, n):
    a = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} must be finite")
    return a


def _braking(brake_decel, brake_from_s, brakes, n):
    """Per-run brake demand and start (validated) with the brake system: the ``braking`` of :func:`_run`."""
    bd = _broadcast("brake_decel", brake_decel, n)
    bt = _broadcast("brake_from_s", brake_from_s, n)
    if np.any(bd < 0.0) or np.any(bd > 15.0):
        raise InputError(f"brake_decel must be within 0-15 m/s^2, got {bd.min():g}-{bd.max():g}")
    if np.any(bt < 0.0):
        raise InputError(f"brake_from_s must be >= 0 s, got {bt.min():g}")
    if not isinstance(brakes, BrakeConfig):
        raise InputError(f"brakes must be a BrakeConfig, got {type(brakes).__name__}")
    return bd, bt, brakes


def _check_conditions(speed, mu):
    if np.any(speed < 1.0) or np.any(speed > 45.0):
        raise InputError(f"speed must be within 1-45 m/s (3.6-162 km/h), got {speed.min():g}-{speed.max():g} m/s")
    from stplan.limits import MU

    if np.any(mu < MU.lo) or np.any(mu > MU.hi):
        raise InputError(f"mu must be within {MU.text()}, got {mu.min():g}-{mu.max():g}")


@dataclass(frozen=True, eq=False)
class BatchResult:
    """Result of a batch of runs: recorded series (runs x time) and per-run summaries.

    Series are read by channel name, ``result["ltr_total"]`` -> array (runs, samples); names in
    :attr:`channels` (SI units, signs of :mod:`stplan.vehicle.dynamics`), plus the derived
    poses ``x_rear, y_rear, x_front, y_front, x_trailer, y_trailer, heading_trailer`` (trailer
    = trailer-tandem centre), ``steer_wheel`` (steering-wheel angle = ratio x road-wheel) and
    ``ltr_axle`` (runs, samples, 5). ``ay_tractor`` / ``ay_trailer`` are the lateral
    accelerations of the units' sprung-mass CGs (vehicle axes, gravity not included; what
    rearward-amplification standards and TruckSim's Ay report); ``ay_ref_*`` are those of the
    reference points O_j (whole-unit CG station at roll-axis height), which miss the roll
    acceleration of a high load.
    """

    t: np.ndarray  # sample times [s]
    dt: float  # integration step [s]
    series: np.ndarray  # raw (runs, samples, NS + NX) [state, aux]; NaN after a terminal event
    speed: np.ndarray  # per run [m/s]
    mu: np.ndarray  # per run [-]
    payload_kg: np.ndarray  # per run [kg]
    status: np.ndarray  # per run: "ok", "diverged", "rollover", "jackknife", "off_path" (tracking error > TRACKING_LIMIT_M)
    reason: np.ndarray  # per run: why a run ended early ("" if it did not)
    t_stop: np.ndarray  # per run: time of the last integrated step [s]
    ltr_tractor_max: np.ndarray  # per run max |LTR_tractor| [-]
    ltr_trailer_max: np.ndarray  # per run max |LTR_trailer| [-]
    ltr_total_max: np.ndarray  # per run max |LTR_total| [-]
    ltr_rear_axle_max: np.ndarray  # per run max |LTR| of the rearmost axle [-]
    ltr_no_steer_max: np.ndarray  # per run max |LTR| without the steer axle [-]
    wheel_lift: np.ndarray  # per run: some axle reached |LTR_i| >= 0.99
    t_first_lift: np.ndarray  # per run time of the first wheel lift [s] (NaN if none)
    saturated: np.ndarray  # per run: some tyre side used >= 95 % of its friction
    max_utilisation: np.ndarray  # per run max tyre friction utilisation [-]
    max_cross_track: np.ndarray  # per run max |cross-track error| of the rear-axle centre [m]
    max_ay_tractor: np.ndarray  # max |a_y| of the tractor sprung-mass CG [m/s^2]
    max_ay_trailer: np.ndarray  # max |a_y| of the trailer sprung-mass CG [m/s^2]
    max_articulation: np.ndarray  # [rad]
    max_steer: np.ndarray  # max |road-wheel angle| [rad]
    max_decel: np.ndarray | None = None  # per run largest deceleration -a_x of the tractor [m/s^2]
    steering_ratio: float = Geometry().steering_ratio  # steering wheel / road wheel [-] (the runs' parameters set it)
    x_rear_offset: float = 0.0  # O_1 -> rear-axle centre [m]
    x_front_offset: float = 0.0  # O_1 -> front bumper [m]
    hitch_offset: float = 0.0  # O_1 -> fifth wheel (behind) [m]
    trailer_l2: float = 0.0  # kingpin -> trailer-tandem centre [m]
    meta: dict = field(default_factory=dict)

    @property
    def n_runs(self) -> int:
        return int(self.series.shape[0])

    @property
    def channels(self) -> tuple[str, ...]:
        return tuple(_CH) + ("x_rear", "y_rear", "x_front", "y_front", "x_trailer", "y_trailer",
                             "heading_trailer", "steer_wheel", "ltr_axle")

    @property
    def ltr_max(self) -> np.ndarray:
        """Largest of tractor/trailer/total max |LTR| per run, capped at 1; 1 for runs not "ok"."""
        m = np.maximum.reduce([self.ltr_tractor_max, self.ltr_trailer_max, self.ltr_total_max])
        m = np.minimum(m, 1.0)
        return np.where(self.status == "ok", m, 1.0)

    @property
    def ltr_bound_by(self) -> np.ndarray:
        """Which of "tractor", "trailer", "total" gave :attr:`ltr_max` per run."""
        stack = np.stack([self.ltr_tractor_max, self.ltr_trailer_max, self.ltr_total_max])
        return np.array(["tractor", "trailer", "total"])[np.argmax(stack, axis=0)]

    def __getitem__(self, name: str) -> np.ndarray:
        s = self.series
        if name in _CH:
            return s[:, :, _CH[name]]
        x, y, psi, gam = s[:, :, K.S_X], s[:, :, K.S_Y], s[:, :, K.S_PSI], s[:, :, K.S_GAM]
        if name == "x_rear":
            return x + self.x_rear_offset * np.cos(psi)
        if name == "y_rear":
            return y + self.x_rear_offset * np.sin(psi)
        if name == "x_front":
            return x + self.x_front_offset * np.cos(psi)
        if name == "y_front":
            return y + self.x_front_offset * np.sin(psi)
        if name == "heading_trailer":
            return psi - gam
        if name in ("x_trailer", "y_trailer"):
            psi2 = psi - gam
            if name == "x_trailer":
                return x - self.hitch_offset * np.cos(psi) - self.trailer_l2 * np.cos(psi2)
            return y - self.hitch_offset * np.sin(psi) - self.trailer_l2 * np.sin(psi2)
        if name == "steer_wheel":
            return self.steering_ratio * s[:, :, _CH["steer"]]
        if name == "ltr_axle":
            return s[:, :, K.NS + K.X_LTRA:K.NS + K.X_LTRA + K.NAX]
        raise KeyError(f"unknown channel {name!r}; known: {', '.join(self.channels)}")

    def frame(self, run: int = 0):
        """pandas DataFrame of one run's series (SI units; steering wheel in rad too)."""
        import pandas as pd

        cols = {"t": self.t}
        for name in self.channels:
            if name == "ltr_axle":
                continue
            cols[name] = self[name][run]
        df = pd.DataFrame(cols)
        n = int(np.searchsorted(self.t, self.t_stop[run], side="right"))
        return df.iloc[:n].reset_index(drop=True)

    def summary(self) -> "object":
        """pandas DataFrame with one row of per-run results."""
        import pandas as pd

        return pd.DataFrame({
            "speed": self.speed, "mu": self.mu, "payload_kg": self.payload_kg, "status": self.status,
            "reason": self.reason, "ltr_max": self.ltr_max, "ltr_bound_by": self.ltr_bound_by,
            "ltr_tractor_max": self.ltr_tractor_max, "ltr_trailer_max": self.ltr_trailer_max,
            "ltr_total_max": self.ltr_total_max, "ltr_rear_axle_max": self.ltr_rear_axle_max,
            "wheel_lift": self.wheel_lift, "saturated": self.saturated,
            "max_cross_track": self.max_cross_track, "max_ay_tractor": self.max_ay_tractor,
            "max_ay_trailer": self.max_ay_trailer, "max_articulation": self.max_articulation,
            "max_steer": self.max_steer, "max_decel": self.max_decel, "t_stop": self.t_stop,
        })


def _cg_per_run(payload_cg_m, n: int) -> list[float | None]:
    """The payload CG of each run [m]: one value (None: the default rule) or one per run (NaN: the default rule)."""
    if payload_cg_m is None:
        return [None] * n
    arr = np.asarray(payload_cg_m, dtype=float)
    if arr.ndim == 0:
        return [float(arr)] * n
    if arr.shape != (n,):
        raise InputError(f"payload_cg_m must be one value or one per run ({n}), got shape {arr.shape}")
    return [None if math.isnan(c) else float(c) for c in arr]


def _params_arrays(payloads: np.ndarray, speeds: np.ndarray, driver: DriverConfig, closed_loop: bool = True,
                   payload_cg_m=None, brakes: BrakeConfig = DEFAULT_BRAKES):
    ps = np.empty((payloads.size, K.NP))
    pa = np.empty((payloads.size, K.NAX, K.NA))
    gt = None
    cache = {}
    gcache = {}
    cgs = _cg_per_run(payload_cg_m, payloads.size)
    for i, (m, u) in enumerate(zip(payloads, speeds)):
        key = (float(m), cgs[i])
        if key not in cache:
            p = make_params(key[0], payload_cg_m=cgs[i])
            cache[key] = (p, *pack(p, brakes))
        p, a, b = cache[key]
        gkey = (*key, float(u))
        if gkey not in gcache:
            if closed_loop:
                gcache[gkey] = driver_vector(key[0], float(u), driver, payload_cg_m=cgs[i])
            else:  # open loop: no driver gains needed
                gcache[gkey] = np.zeros(int(pack_driver(driver)[K.D_NG]) + K.NKX + driver.n_preview + K.NFF)
        g = gcache[gkey]
        ps[i], pa[i] = a, b
        if gt is None:
            gt = np.empty((payloads.size, g.size))
        gt[i] = g
    return ps, pa, gt, cache[(float(payloads[0]), cgs[0])][0]


def _road_bank(roads: list[_Road], ridx: np.ndarray, hints: np.ndarray, drv: np.ndarray) -> np.ndarray:
    """The roads as one ``(roads, NR, samples)`` array; each run's road header and station hint into ``drv``."""
    bank = np.zeros((len(roads), K.NR, max(r.n for r in roads)))
    for j, r in enumerate(roads):
        bank[j, :, : r.n] = r.table
    for i in range(drv.shape[0]):
        roads[int(ridx[i])].into(drv[i], float(hints[i]))
    return bank


def _run(mode, y0, payload, speed, mu, driver, roads, paths_packed, olt0, oldt, olv, dt, nsteps, record_every, keep_series,
         payload_cg_m=None, c2=None, braking=None, lmode=0.0):
    """Pack and run a batch; ``roads = (list of _Road, road index per run, rear-axle start station per run)``,
    ``c2`` the feed-forward's second gain per run (see :func:`_feedforward_c2`), ``braking`` =
    (brake demand [m/s^2], its start [s] per run, BrakeConfig) or None (hold the speed)."""
    n = y0.shape[0]
    if braking is None:
        braking = (np.zeros(n), np.zeros(n), DEFAULT_BRAKES)
    ps, pa, gt, p0 = _params_arrays(payload, speed, driver, closed_loop=(mode == 0), payload_cg_m=payload_cg_m,
                                    brakes=braking[2])
    if c2 is not None:
        gt[:, -1] = c2
    y0 = np.array(y0, dtype=float)
    y0[:, K.S_U] = speed
    drv = np.tile(pack_driver(driver), (n, 1))
    drv[:, K.D_VT] = speed
    drv[:, K.D_LMODE] = lmode
    drv[:, K.D_BDEC] = braking[0]
    drv[:, K.D_BT0] = braking[1]
    bank = _road_bank(roads[0], roads[1], roads[2], drv)
    npts = np.array([pp[2].size for pp in paths_packed], dtype=np.int64)
    kmax = int(npts.max())
    pyv = np.empty((n, kmax))
    psl = np.empty((n, kmax))
    x0 = np.empty(n)
    dxs = np.empty(n)
    for i, (a, b, yy, sl) in enumerate(paths_packed):
        x0[i], dxs[i] = a, b
        pyv[i, : yy.size] = yy
        pyv[i, yy.size:] = yy[-1]
        psl[i, : sl.size] = sl
        psl[i, sl.size:] = sl[-1]
    nrec = (nsteps // record_every + 1) if keep_series else 0
    series = np.full((n, nrec, K.NS + K.NX), np.nan)
    summ = np.zeros((n, K.NM))
    status = np.zeros(n, dtype=np.int64)
    K.run_batch(mode, np.ascontiguousarray(y0), ps, pa, mu, speed, drv, gt, bank, roads[1], x0, dxs, pyv, psl, npts,
                olt0, oldt, olv, dt, nsteps, record_every if keep_series else 0, series, summ, status)
    st = np.array([STATUS_NAMES[int(s)] for s in status], dtype=object)
    rs = np.array([REASONS[int(s)] for s in status], dtype=object)
    if mode == 0:
        # a run that did not follow its path is outside the boundary (stplan.boundary.TRACKING_LIMIT_M)
        off = (st == "ok") & (summ[:, K.M_XT] > TRACKING_LIMIT_M)
        st[off] = "off_path"
        rs[off] = [f"rear axle {x:.2f} m off the path (limit {TRACKING_LIMIT_M} m)" for x in summ[off, K.M_XT]]
    t = np.arange(nrec) * dt * record_every
    return BatchResult(
        t=t, dt=dt, series=series, speed=speed, mu=mu, payload_kg=payload, status=st, reason=rs,
        t_stop=summ[:, K.M_TEND], ltr_tractor_max=summ[:, K.M_LTR1], ltr_trailer_max=summ[:, K.M_LTR2],
        ltr_total_max=summ[:, K.M_LTRT], ltr_rear_axle_max=summ[:, K.M_LTRREAR], ltr_no_steer_max=summ[:, K.M_LTRNS],
        wheel_lift=summ[:, K.M_LIFT] > 0, t_first_lift=summ[:, K.M_TLIFT], saturated=summ[:, K.M_SAT] > 0,
        max_utilisation=summ[:, K.M_UTIL], max_cross_track=summ[:, K.M_XT], max_ay_tractor=summ[:, K.M_AY1],
        max_ay_trailer=summ[:, K.M_AY2], max_articulation=summ[:, K.M_GAM], max_steer=summ[:, K.M_DEL],
        max_decel=summ[:, K.M_DEC],
        steering_ratio=p0.steering_ratio, x_rear_offset=p0.x_rear, x_front_offset=p0.x_front,
        hitch_offset=p0.c, trailer_l2=p0.l2,
        meta={"driver": driver, "record_every": record_every, "payload_cg_m": payload_cg_m, "brakes": braking[2],
              "brake_decel": braking[0], "brake_from_s": braking[1]},
    )


@functools.lru_cache(maxsize=1024)
def _feedforward_c2(payload_kg: float, payload_cg_m: float | None, speed: float, mu: float, curvature: float,
                    driver: DriverConfig) -> float:
    """The driver's second curvature feed-forward gain ``c2`` [rad m^2] for a curve of ``|curvature|``.

    ``c1`` (:func:`stplan.vehicle.driver.curvature_feedforward`) makes steady tracking of a curve
    an equilibrium of the driver's *linear* model. The model is not linear at 0.1-0.2 g: with
    ``c1`` alone a 40-t truck on a 600-m arc at 100 km/h settles 0.8 cm off, and a run started in
    steady cornering sees a 0.007-rad step in the command. ``c2`` is chosen so that the nonlinear
    steady cornering at this curvature (rear axle on the path) is exactly an equilibrium:
    ``delta_ss = LQ(steady state) + kappa (c1 + c2 |kappa|)``; by symmetry the correction is odd
    in kappa, and it grows about as ``kappa |kappa|``.
    """
    if driver.law != "lq_preview" or curvature == 0.0:
        return 0.0
    kappa = abs(float(curvature))
    p = make_params(payload_kg, payload_cg_m=payload_cg_m)
    steady = _cornering(payload_kg, payload_cg_m, speed, mu, kappa)
    if steady is None:  # no steady turn at this curvature: c1 alone (the run shows what happens)
        return 0.0
    road = _arc_road(kappa, -10.0, speed * driver.preview_window_s + ROAD_MARGIN_M)
    drv = pack_driver(driver)
    road.into(drv, 0.0)
    gt = driver_vector(payload_kg, speed, driver, payload_cg_m=payload_cg_m).copy()
    c1 = float(gt[-K.NFF])
    gt[-K.NFF:] = 0.0
    y = _initial_state(p, 0.0, 0.0, -float(steady[K.NS]), steady)
    lq = K.lq_command(y, pack(p)[0], float(speed), drv, gt, road.table, 0.0, 1.0, np.zeros(2), np.zeros(2), 2)
    return ((float(steady[K.S_DEL]) - lq) / kappa - c1) / kappa


def _initial_state(params: VehicleParams, x_rear: float, y_rear: float, heading: float, steady=None) -> np.ndarray:
    """State with the rear-axle centre at (x_rear, y_rear), tractor ``heading``; straight running, or ``steady``
    (the vehicle states of :func:`_cornering`)."""
    y = np.zeros(K.NS) if steady is None else np.array(steady[:K.NS])
    y[K.S_X] = x_rear - params.x_rear * math.cos(heading)
    y[K.S_Y] = y_rear - params.x_rear * math.sin(heading)
    y[K.S_PSI] = heading
    return y


def _start_on_road(params: VehicleParams, road: _Road, s: float, d: float, h0: float, speed: float, mu: float,
                   payload_cg_m: float | None) -> np.ndarray | None:
    """Initial state: rear-axle centre at Frenet point (s, d), moving at relative heading ``h0``, settled.

    On a curve the run starts in steady cornering at the path's curvature there (not from straight
    running, which would add a transient the path did not cause): the rear axle moves along the
    path's tangent, the tractor heads ``beta_rear`` off it. None where no steady turn exists.
    """
    x, y, theta, kap = road.pose(s, d)
    if kap == 0.0:
        return _initial_state(params, x, y, theta + h0)
    steady = _cornering(float(params.payload_kg), payload_cg_m, float(speed), float(mu), kap / (1.0 - kap * d))
    return None if steady is None else _initial_state(params, x, y, theta + h0 - steady[K.NS], steady)


def _reference_curvature(road: _Road, s: float, d: float) -> float:
    """The curvature the feed-forward's ``c2`` is fitted at: the path's at the start, else the road's largest."""
    kap = road.pose(s, d)[3]
    return abs(kap / (1.0 - kap * d)) if kap != 0.0 else float(np.abs(road.table[K.R_K]).max())


def _starts(paths_start, roads, ridx, payload, speed, mu, driver, payload_cg_m):
    """Initial states, feed-forward ``c2`` and "a steady turn exists" per run (``paths_start`` = (s, d, h0))."""
    s_start, d_start, h0 = paths_start
    n = s_start.size
    y0, c2, ok = np.empty((n, K.NS)), np.zeros(n), np.ones(n, dtype=bool)
    cgs = _cg_per_run(payload_cg_m, n)
    for i in range(n):
        p = make_params(float(payload[i]), payload_cg_m=cgs[i])
        road = roads[ridx[i]]
        y = _start_on_road(p, road, s_start[i], d_start[i], h0[i], speed[i], mu[i], cgs[i])
        if y is None:  # no steady turn on this curve at this speed: the run fails (simulated from a placeholder)
            ok[i] = False
            x, yy, theta, _ = road.pose(s_start[i], d_start[i])
            y = _initial_state(p, x, yy, theta + h0[i])
        y0[i] = y
        if ok[i] and not road.flat:
            c2[i] = _feedforward_c2(float(payload[i]), cgs[i], float(speed[i]), float(mu[i]),
                                    _reference_curvature(road, s_start[i], d_start[i]), driver)
    return y0, c2, ok


def simulate_lane_changes(
    paths: Sequence,
    speed,
    mu,
    payload_kg,
    driver: DriverConfig = DEFAULT_DRIVER,
    dt: float = DT,
    t_end: float | None = None,
    record_every: int = 2,
    keep_series: bool = True,
    payload_cg_m: float | None = None,
    road: RoadReference | Sequence[RoadReference] | None = None,
    road_curvature=None,
    brake_decel=0.0,
    brake_from_s=0.0,
    brakes: BrakeConfig = DEFAULT_BRAKES,
) -> BatchResult:
    """Closed-loop runs of the preview driver along each path (speed held, or braking), all at once.

    Parameters
    ----------
    paths : sequence of ReferencePath
        Paths of the tractor rear-axle centre: ``x`` increasing. On a road, ``x`` is the
        station along its reference line and ``y`` the lateral offset from it (+ = left);
        without one, the road is the x axis, where ``(x, y)`` are world coordinates.
    speed : float or array_like
        Forward speed [m/s], one value or one per run.
    mu : float or array_like
        Road friction [-], one value or one per run.
    payload_kg : float or array_like
        Trailer payload [kg] (0-40 000), one value or one per run.
    driver : DriverConfig
        The driver (keep the default to compare planners).
    dt : float
        Integration step [s].
    t_end : float, optional
        Duration [s]; default: run-in + path + :data:`SETTLE_S` for the slowest run.
    record_every : int
        Record every n-th step (2 -> 10 ms samples).
    keep_series : bool
        False keeps only per-run summaries (no memory for long batches).
    payload_cg_m : float or array_like, optional
        Payload CG height above the ground [m] for every run, or one per run (NaN: the default
        rule for that run; see :func:`stplan.vehicle.params.make_params`); None: the default
        payload rule.
    road : RoadReference or sequence of RoadReference, optional
        The road the paths are laid along (one, or one per run). It must cover the run-in
        and the path; beyond its end it continues straight along its last tangent.
    road_curvature : float or array_like, optional
        Shortcut for a circular road of this signed curvature [1/m] (+ = turning left; one
        value or one per run) through the origin heading +x at station 0, covering the whole
        run. None or 0: the straight road (the x axis). Not with ``road``.
    brake_decel : float or array_like
        Brake demand [m/s^2] (one value or one per run) applied from ``brake_from_s`` on and
        held to the end (the achieved deceleration comes from the model: lag, friction, ABS or
        lock). 0 (default): the speed controller holds ``speed``.
    brake_from_s : float or array_like
        Time from the run's start at which the brake demand starts [s].
    brakes : BrakeConfig
        Brake system (lag, balance, ABS per axle; :func:`stplan.vehicle.params.brake_config`).

    Returns
    -------
    BatchResult
        ``station`` / ``offset`` are the rear axle's Frenet coordinates on the road;
        ``cross_track`` its normal distance to the path; ``speed`` / ``accel`` the forward
        speed and longitudinal acceleration.

    Notes
    -----
    On a curve a run starts in steady cornering at the path's curvature at the start of the
    run-in (docs/roll_model.md#driver-on-curved-roads).
    """
    paths = list(paths)
    n = len(paths)
    if n == 0:
        raise InputError("simulate_lane_changes needs at least one path")
    speed = _broadcast("speed", speed, n)
    mu = _broadcast("mu", mu, n)
    payload = _broadcast("payload_kg", payload_kg, n)
    _check_conditions(speed, mu)
    if not (0.0 < dt <= 0.02):
        raise InputError(f"dt must be within (0, 0.02] s, got {dt}")
    record_every = max(int(record_every), 1)
    lead = np.array([lead_in(u, driver) for u in speed])
    h0 = np.array([float(p.heading[0]) for p in paths])
    s_start = np.array([float(p.x[0]) for p in paths]) - lead * np.cos(h0)
    d_start = np.array([float(p.y[0]) for p in paths]) - lead * np.sin(h0)
    x_end = np.array([float(p.x[-1]) for p in paths])
    durations = (lead + x_end - np.array([float(p.x[0]) for p in paths])) / speed + SETTLE_S
    if t_end is None:
        t_end = float(durations.max())
    nsteps = int(math.ceil(t_end / dt - 1e-9))
    # what the rear axle and its preview can reach (5 % for a run on the outside of a curve)
    s_reach = s_start + speed * (1.05 * nsteps * dt + driver.preview_window_s)
    roads, ridx = _run_roads(road, road_curvature, n, s_start, s_reach, x_end)
    y0, c2, ok = _starts((s_start, d_start, h0), roads, ridx, payload, speed, mu, driver, payload_cg_m)
    olv = np.zeros((n, 1))
    braking = _braking(brake_decel, brake_from_s, brakes, n)
    res = _run(0, y0, payload, speed, mu, driver, (roads, ridx, s_start), [pack_path(p) for p in paths], 0.0, 1.0, olv, dt,
               nsteps, record_every, keep_series, payload_cg_m, c2, braking)
    if not ok.all():
        res.status[~ok] = "diverged"
        res.reason[~ok] = "no steady turn on this curve at this speed (past the rollover or friction limit)"
    res.meta.update({"x_start": np.array([float(p.x[0]) for p in paths]), "x_end": x_end,
                     "road": "x axis" if road is None and road_curvature is None else ("arc" if road is None else "given"),
                     "road_curvature": None if road_curvature is None else _broadcast("road_curvature", road_curvature, n)})
    return res


def simulate_open_loop(
    delta_values,
    delta_dt: float,
    speed,
    mu,
    payload_kg,
    t_end: float,
    dt: float = DT,
    record_every: int = 2,
    keep_series: bool = True,
    payload_cg_m: float | None = None,
    brake_decel=0.0,
    brake_from_s=0.0,
    brakes: BrakeConfig = DEFAULT_BRAKES,
    prescribed_speed: bool = False,
) -> BatchResult:
    """Open-loop runs: prescribed road-wheel angle (steer ramps, sine steer) from straight running.

    Parameters
    ----------
    delta_values : array_like, shape (samples,) or (runs, samples)
        Road-wheel angle [rad] at ``t = k * delta_dt`` (linear in between, held after the end).
    delta_dt : float
        Spacing of ``delta_values`` [s].
    speed, mu, payload_kg : float or array_like
        Per run or one value.
    t_end : float
        Duration [s].
    payload_cg_m : float, optional
        Payload CG height above the ground [m]; None: the default payload rule.
    brake_decel, brake_from_s, brakes
        Brake demand [m/s^2] from ``brake_from_s`` [s] on, and the brake system, as in
        :func:`simulate_lane_changes` (default: no braking, the speed is held).
    prescribed_speed : bool
        True: the speed is prescribed, held by an external force at the tractor CG (no drive
        force at the tyres, as model version 3): the reference condition of the steady-ramp
        SRT (a tilt-table-like threshold without the tyre drag of the ramp). False (default):
        the drive holds it.

    Returns
    -------
    BatchResult
        ``cross_track`` is the rear axle's offset from the initial straight line.
    """
    dv = np.atleast_2d(np.asarray(delta_values, dtype=float))
    n = max(dv.shape[0], np.size(speed), np.size(mu), np.size(payload_kg), np.size(brake_decel), np.size(brake_from_s))
    dv = np.broadcast_to(dv, (n, dv.shape[1])).copy()
    speed = _broadcast("speed", speed, n)
    mu = _broadcast("mu", mu, n)
    payload = _broadcast("payload_kg", payload_kg, n)
    _check_conditions(speed, mu)
    y0 = np.zeros((n, K.NS))
    p = make_params(float(payload[0]), payload_cg_m=payload_cg_m)
    y0[:, K.S_X] = -p.x_rear
    line = (0.0, 1.0, np.zeros(2), np.zeros(2))
    nsteps = int(math.ceil(t_end / dt - 1e-9))
    roads = ([_straight_road()], np.zeros(n, dtype=np.int64), np.zeros(n))
    braking = _braking(brake_decel, brake_from_s, brakes, n)
    return _run(1, y0, payload, speed, mu, DEFAULT_DRIVER, roads, [line] * n, 0.0, float(delta_dt), dv,
                dt, nsteps, max(int(record_every), 1), keep_series, payload_cg_m, braking=braking,
                lmode=2.0 if prescribed_speed else 0.0)


# ============================================================================ SUMO loop
@dataclass(frozen=True)
class TruckState:
    """State of the single-vehicle model after :meth:`TruckModel.advance` (world frame, SI)."""

    t: float  # model time since reset [s]
    x: float  # tractor rear-axle (drive-tandem) centre [m]
    y: float  # [m]
    heading: float  # tractor heading [rad]
    front_x: float  # tractor front-bumper centre [m]
    front_y: float  # [m]
    trailer_x: float  # trailer-tandem centre [m]
    trailer_y: float  # [m]
    trailer_heading: float  # [rad]
    trailer_rear_x: float  # trailer rear-end centre [m]
    trailer_rear_y: float  # [m]
    articulation: float  # psi1 - psi2 [rad]
    speed: float  # tractor forward speed [m/s] (a state of the model)
    lateral_velocity: float  # lateral velocity of O_1, tractor axes [m/s]
    steer: float  # road-wheel angle [rad]
    steer_wheel: float  # steering-wheel angle [rad]
    yaw_rate: float  # tractor [rad/s]
    yaw_rate_trailer: float  # [rad/s]
    ay_tractor: float  # lateral acceleration of the tractor sprung-mass CG [m/s^2]
    ay_trailer: float  # lateral acceleration of the trailer sprung-mass CG [m/s^2]
    roll_tractor: float  # [rad]
    roll_trailer: float  # [rad]
    ltr_tractor: float  # signed, + = right side loaded [-]
    ltr_trailer: float  # [-]
    ltr_total: float  # [-]
    ltr_axle: tuple  # per axle (steer, drive1, drive2, trailer1, trailer2) [-]
    wheel_lift: bool  # some axle at |LTR_i| >= 0.99 now
    saturated: bool  # some tyre side at >= 95 % of its friction now
    cross_track: float  # rear-axle centre to path, + = path to the left [m]
    status: str  # "ok", "rollover", "jackknife", "diverged"
    station: float = math.nan  # road station of the rear-axle centre [m]
    offset: float = math.nan  # its lateral offset from the road reference line, + = left [m]
    accel: float = 0.0  # longitudinal acceleration of the tractor, + forward [m/s^2]
    brake_demand: float = 0.0  # brake demand in force now [m/s^2] (0 under speed control unless it brakes)
    brake_level: float = 0.0  # achieved brake pressure after the lag, fraction of full [-]
    target_speed: float = math.nan  # speed the controller holds (NaN while a brake demand is applied) [m/s]
    utilisation_axle: tuple = ()  # per axle: largest friction utilisation of its sides [-]

    @property
    def ltr_rear_axle(self) -> float:
        return self.ltr_axle[-1]

    @property
    def ltr_max_abs(self) -> float:
        """max(|LTR_tractor|, |LTR_trailer|, |LTR_total|), capped at 1."""
        return min(max(abs(self.ltr_tractor), abs(self.ltr_trailer), abs(self.ltr_total)), 1.0)


class TruckModel:
    """One tractor-semitrailer for the SUMO loop: reset, set a path, advance in fixed substeps.

    Parameters
    ----------
    payload_kg : float
        Trailer payload [kg].
    mu : float
        Road friction [-] (may be changed between calls via the attribute ``mu``).
    driver : DriverConfig
    substep : float
        Integration step [s] (:data:`DT`).
    payload_cg_m : float, optional
        Payload CG height above the ground [m]; None: the default payload rule.
    brakes : BrakeConfig
        Brake system (lag, balance, ABS per axle).

    Notes
    -----
    The forward speed is a state (model version 4): :meth:`advance` either tracks a target
    speed with the internal speed controller (drive force, engine brake and service brakes up
    to ``brakes.service_decel``) or applies a brake demand; the achieved deceleration comes
    from the brakes' lag, the friction and ABS. The driver's LQ gains follow the target speed.
    Without a path the driver holds the straight line through the reset pose. After a
    terminal event the model freezes and ``status`` says why.
    """

    def __init__(self, payload_kg: float = 0.0, mu: float = 0.9, driver: DriverConfig = DEFAULT_DRIVER, substep: float = DT,
                 payload_cg_m: float | None = None, brakes: BrakeConfig = DEFAULT_BRAKES):
        self.params = make_params(payload_kg, payload_cg_m=payload_cg_m)
        self.payload_cg_m = payload_cg_m
        self.mu = float(mu)
        self.driver = driver
        self.substep = float(substep)
        self.brakes = brakes
        self._ps, self._pa = pack(self.params, brakes)
        self._drv = pack_driver(driver)
        self._gt = driver_vector(self.params.payload_kg, 20.0, driver, payload_cg_m=payload_cg_m)
        self._gt_speed = 20.0
        self._y = np.zeros(K.NS)
        self._aux = np.zeros(K.NX)
        self._summ = np.zeros(K.NM)
        self._t = 0.0
        self._u = 20.0
        self._status = K.ST_OK
        self._road = _straight_road()
        self._c2 = 0.0
        self._path = (0.0, 1.0, np.zeros(2), np.zeros(2), 2)
        self.reset(0.0, 0.0, 0.0, 20.0)

    def reset(self, x: float, y: float, heading: float, speed: float, curvature: float = 0.0,
              brake_decel: float = 0.0) -> TruckState:
        """Settle the vehicle at rear-axle centre (x, y) [m], ``heading`` [rad], ``speed`` [m/s].

        ``curvature`` [1/m]: 0 settles it in straight running along ``heading`` (the tractor
        heading); otherwise in steady cornering with the rear-axle centre on a circle of that
        signed curvature (+ = turning left) whose tangent at (x, y) is ``heading`` (the
        direction of travel, e.g. the lane's; the tractor itself heads ``beta_rear`` of
        :func:`stplan.vehicle.dynamics.steady_cornering` off it, as :attr:`TruckState.heading`
        then reports). Until a path is set the driver holds the line through the reset pose:
        that straight line, or that circle.

        ``brake_decel`` [m/s^2] (>= 0): the brakes are already applied at this deceleration (a
        take-over from a simulator that was braking): the brake level starts there instead of at
        rest, so that the air-brake lag is not paid a second time (docs/roll_model.md#inputs-a-target-speed-or-a-brake-demand).
        """
        if not speed > 0.5:
            raise InputError(f"TruckModel needs a forward speed > 0.5 m/s, got {speed}")
        if not (math.isfinite(brake_decel) and brake_decel >= 0.0):
            raise InputError(f"TruckModel.reset: brake_decel must be finite and >= 0, got {brake_decel}")
        kappa = float(curvature)
        _check_curvature(np.array([kappa]))
        if abs(kappa) < STRAIGHT_CURVATURE:
            # zero up to round-off (2.2e-10 1/m seen on the straight after a curve), where the steady-turn
            # solve may not converge: straight running is that turn to within round-off
            kappa = 0.0
        if kappa == 0.0:
            y0 = _initial_state(self.params, float(x), float(y), float(heading))
            road = _straight_road((float(x), float(y)), float(heading))
        else:
            steady = _cornering(float(self.params.payload_kg), self.payload_cg_m, float(speed), self.mu, kappa)
            if steady is None:
                raise InputError(f"TruckModel.reset: no steady turn at curvature {kappa:g} 1/m and {speed:g} m/s "
                                 f"(past the rollover or friction limit)")
            y0 = _initial_state(self.params, float(x), float(y), float(heading) - steady[K.NS], steady)
            # one turn of the circle (at most 5 km), straight beyond
            road = _arc_road(kappa, -100.0, min(2 * math.pi / abs(kappa), 5_000.0), (float(x), float(y)), float(heading))
        self._y = y0
        self._y[K.S_U] = float(speed)
        self._y[K.S_BRK] = min(float(brake_decel) / float(self._ps[K.P_AFULL]), 1.0)
        self._u = float(speed)
        self._drv[K.D_LMODE] = 0.0
        self._drv[K.D_BCMD] = 0.0
        self._drv[K.D_AFF] = 0.0
        self._drv[K.D_VT] = self._u
        self._update_gains()
        self._t = 0.0
        self._status = K.ST_OK
        self._summ[:] = 0.0
        self._path = (0.0, 1.0, np.zeros(2), np.zeros(2), 2)
        self._set_road(road, 0.0, kappa)
        return self.state()

    def set_path(self, path, origin: tuple[float, float] = (0.0, 0.0), heading: float = 0.0,
                 road: RoadReference | None = None) -> None:
        """Follow ``path`` (a ReferencePath of the rear-axle centre).

        Without ``road`` the path is in world coordinates (x increasing along the road) by
        default; ``origin`` and ``heading`` place a path given in its own frame: world =
        origin + R(heading) * path, a straight road. With ``road`` (a
        :class:`stplan.road.RoadReference`) the path's x are stations along it and its y
        lateral offsets from it (+ = left); beyond its ends the road continues straight.
        """
        if road is None:
            r = _straight_road((float(origin[0]), float(origin[1])), float(heading))
        else:
            if tuple(origin) != (0.0, 0.0) or heading != 0.0:
                raise InputError("set_path: origin and heading place a path on a straight road; with road= the path's "
                                 "x are stations along the road")
            r = _reference_road(road)
        x0, dx, yy, sl = pack_path(path)
        self._path = (x0, dx, np.ascontiguousarray(yy), np.ascontiguousarray(sl), int(yy.size))
        s = self.state()
        station, _ = r.station_of(s.x, s.y)
        self._set_road(r, station, 0.0 if r.flat else float(np.abs(r.table[K.R_K]).max()))

    def _set_road(self, road: _Road, station: float, kappa_ref: float) -> None:
        # the feed-forward's c2 is fitted once per road at its reference curvature (not at every speed change)
        self._road = road
        road.into(self._drv, station)
        self._c2 = _feedforward_c2(float(self.params.payload_kg), self.payload_cg_m, self._u, self.mu, abs(kappa_ref),
                                   self.driver)
        self._gt[-1] = self._c2
        self._refresh()

    def _update_gains(self):
        # the LQ gains depend on speed: follow it (interpolated in the cached gain grid)
        if self.driver.law == "lq_preview" and abs(self._u - self._gt_speed) > 1e-3:
            self._gt = driver_vector(self.params.payload_kg, self._u, self.driver, payload_cg_m=self.payload_cg_m)
            self._gt[-1] = self._c2
            self._gt_speed = self._u

    def _refresh(self):
        x0, dx, yy, sl, n = self._path
        if self.driver.law == "lq_preview":
            self._drv[K.D_HOLD] = K.lq_command(self._y, self._ps, self._u, self._drv, self._gt, self._road.table, x0, dx, yy,
                                               sl, n)
        K.closed_loop_rhs(self._y, self._ps, self._pa, self.mu, self._u, self._drv, self._gt, self._road.table,
                          x0, dx, yy, sl, n, np.zeros(K.NS), self._aux, np.zeros((K.WK_ROWS, K.WK_N)),
                          np.zeros(K.WK_N, dtype=np.int64))

    def advance(self, dt: float, speed: float | None = None, *, decel: float | None = None) -> TruckState:
        """Integrate ``dt`` seconds (rounded to whole substeps, at least one).

        Parameters
        ----------
        dt : float
            Time to advance [s].
        speed : float, optional
            Target speed [m/s] (> 0.5): the speed controller tracks it (drive force, engine
            brake, service brakes up to ``brakes.service_decel``); a constant target is held
            within a few mm/s.
        decel : float, optional
            Brake demand [m/s^2] (>= 0) for this step, the drive released (0: coast); not with
            ``speed``.
            What the truck achieves comes from the physics (brake lag, friction, ABS or lock).

        With neither, the speed controller holds the last target speed (that of the last call
        with ``speed``, or of :meth:`reset`).
        """
        if decel is not None:
            if speed is not None:
                raise InputError("TruckModel.advance: give speed or decel, not both")
            if not (math.isfinite(decel) and 0.0 <= decel <= 15.0):
                raise InputError(f"TruckModel.advance: decel must be within 0-15 m/s^2, got {decel}")
            self._drv[K.D_LMODE] = 1.0
            self._drv[K.D_BCMD] = float(decel)
            self._drv[K.D_AFF] = 0.0
        else:
            aff = 0.0
            if speed is not None:
                if not speed > 0.5:
                    raise InputError(f"TruckModel needs a forward speed > 0.5 m/s, got {speed}")
                # a target that moves between calls: its rate is fed forward (ramps tracked without lag)
                if self._drv[K.D_LMODE] == 0.0:
                    aff = (float(speed) - self._u) / max(dt, self.substep)
                self._u = float(speed)
                self._update_gains()
            self._drv[K.D_AFF] = aff
            self._drv[K.D_LMODE] = 0.0
            self._drv[K.D_BCMD] = 0.0
        if self._status != K.ST_OK:
            return self.state()
        nsub = max(int(round(dt / self.substep)), 1)
        x0, dx, yy, sl, n = self._path
        self._status = int(K.advance_one(self._y, self._ps, self._pa, self.mu, self._u, self._drv, self._gt,
                                         self._road.table, x0, dx, yy, sl, n, self.substep, nsub, self._aux, self._summ))
        self._t += nsub * self.substep
        return self.state()

    def state(self) -> TruckState:
        """The current :class:`TruckState`."""
        p = self.params
        y, a = self._y, self._aux
        psi, gam = y[K.S_PSI], y[K.S_GAM]
        cp, sp = math.cos(psi), math.sin(psi)
        psi2 = psi - gam
        c2, s2 = math.cos(psi2), math.sin(psi2)
        kx, ky = y[K.S_X] - p.c * cp, y[K.S_Y] - p.c * sp
        ltr_axle = tuple(float(a[K.X_LTRA + i]) for i in range(K.NAX))
        return TruckState(
            t=self._t,
            x=y[K.S_X] + p.x_rear * cp, y=y[K.S_Y] + p.x_rear * sp, heading=psi,
            front_x=y[K.S_X] + p.x_front * cp, front_y=y[K.S_Y] + p.x_front * sp,
            trailer_x=kx - p.l2 * c2, trailer_y=ky - p.l2 * s2, trailer_heading=psi2,
            trailer_rear_x=kx - p.trailer_rear * c2, trailer_rear_y=ky - p.trailer_rear * s2,
            articulation=gam, speed=y[K.S_U], lateral_velocity=y[K.S_V1],
            steer=y[K.S_DEL], steer_wheel=p.steering_ratio * y[K.S_DEL],
            yaw_rate=y[K.S_R1], yaw_rate_trailer=y[K.S_R2],
            ay_tractor=a[K.X_AY1], ay_trailer=a[K.X_AY2], roll_tractor=y[K.S_PHI1], roll_trailer=y[K.S_PHI2],
            ltr_tractor=a[K.X_LTR1], ltr_trailer=a[K.X_LTR2], ltr_total=a[K.X_LTRT], ltr_axle=ltr_axle,
            wheel_lift=bool(max(abs(v) for v in ltr_axle) >= K.LIFT_LTR), saturated=bool(a[K.X_UTIL] >= K.SAT_UTIL),
            cross_track=a[K.X_XT], status=STATUS_NAMES[self._status], station=a[K.X_XL], offset=a[K.X_OFF],
            accel=a[K.X_AX], brake_demand=self._brake_demand(), brake_level=y[K.S_BRK],
            target_speed=self._u if self._drv[K.D_LMODE] == 0.0 else math.nan,
            utilisation_axle=tuple(float(a[K.X_UA + i]) for i in range(K.NAX)),
        )

    def _brake_demand(self) -> float:
        if self._drv[K.D_LMODE] == 1.0:
            return float(self._drv[K.D_BCMD])
        return float(self._aux[K.X_PCMD] * self.brakes.full_decel)

    @property
    def status(self) -> str:
        return STATUS_NAMES[self._status]

    def copy(self) -> "TruckModel":
        """An independent copy in the same state (for what-if runs from the current state)."""
        twin = object.__new__(TruckModel)
        twin.__dict__.update({k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()})
        return twin
