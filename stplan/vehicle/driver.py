"""Path-following driver: single-point optimal preview steering the tractor rear-axle centre along a path (notes 4.2).

The lane-change paths describe the **tractor rear-axle centre** (drive-tandem centre). The
controller (MacAdam's optimal preview in its single-point limit, the law of the MathWorks
"Predictive Driver" block) predicts where the tractor's centre of gravity (``preview_origin_m``
= 3.57 m ahead of the rear-axle centre) will be ``Tp`` seconds ahead if it kept its current
velocity, takes the signed normal distance ``e_p`` from that point to the path (+ when the path
lies to the left) and commands the road-wheel angle that would close it within ``Tp`` with this
vehicle's own steady-state gain::

    delta_cmd = 2 e_p / (G(u) Tp^2),     |delta_cmd| <= max_steer
    d(delta)/dt = (delta_cmd - delta) / tau_s,   |d(delta)/dt| <= max_steer_rate

``G(u) = a_y / delta`` of the steady turn of *this* model at the run's payload, from a table
over speed (0.5 deg steady turns, :func:`gain_table`, cached per payload).

Why the CG and not the rear axle as the predicted point: the rear axle's lateral motion lags
the steering (it only follows the tractor's yaw), and a preview law on it is lightly damped:
with Tp 1.0-1.2 s and tau_s 0.15 s it left a 0.15-0.25 m weave 4 s after a 4-s lane change at
100 km/h. The CG's side-slip velocity responds at once to the front-tyre force, which gives
the loop its damping (residual 0.05-0.07 m, as in the notes' prototype). The rear axle still
follows the path: in a steady curve of radius R the CG-prediction offset is only
~(3.57 m)^2 / (2 R), 2 cm at R = 300 m. The cross-track error is always reported at the
rear-axle centre.

LTR depends on the driver as much as on the path (notes 4.4: preview and lag change LTR by
tens of per cent), so :data:`DEFAULT_DRIVER` is fixed once and used by every planner and
every baseline: Tp = 1.0 s (with it the tractor's peak a_y in a 4-s, 3.5-m lane change at
100 km/h is the path's own, 0.114 vs 0.110 g, i.e. the path is tracked rather than cut; 1.2 s
gives 0.100 g), tau_s = 0.15 s, |delta| <= 0.5 rad (GOPS max_steer), |d delta/dt| <= 20 deg/s at
the road wheels (500 deg/s at the steering wheel, ratio 25).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from stplan.errors import InputError
from stplan.vehicle import _kernels as K
from stplan.vehicle.dynamics import steady_turn
from stplan.vehicle.params import Geometry, make_params

__all__ = ["DriverConfig", "DEFAULT_DRIVER", "GAIN_SPEEDS", "GAIN_DELTA", "GAIN_MU", "gain_table", "steady_gain", "pack_driver"]

GAIN_SPEEDS = np.arange(2.0, 46.0, 1.0)  # speed grid of the gain table [m/s]
GAIN_DELTA = math.radians(0.5)  # road-wheel angle of the gain turns [rad]
GAIN_MU = 1.0  # friction of the gain turns [-]; the initial cornering stiffness does not depend on mu


@dataclass(frozen=True)
class DriverConfig:
    """Preview path-following driver (notes 4.2). One fixed default for every planner."""

    preview_time_s: float = 1.0  # preview time Tp [s]
    steer_lag_s: float = 0.15  # first-order steering lag tau_s [s]
    max_steer_rad: float = 0.5  # road-wheel angle limit [rad]
    max_steer_rate_rad_s: float = math.radians(20.0)  # road-wheel rate limit [rad/s]
    preview_origin_m: float = 3.57  # predicted point ahead of the tractor rear-axle centre (3.57: tractor CG) [m]

    def __post_init__(self):
        if not (isinstance(self.preview_origin_m, (int, float)) and math.isfinite(self.preview_origin_m)):
            raise InputError(f"DriverConfig.preview_origin_m must be a finite number, got {self.preview_origin_m!r}")
        for name in ("preview_time_s", "steer_lag_s", "max_steer_rad", "max_steer_rate_rad_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"DriverConfig.{name} must be a positive number, got {v!r}")


DEFAULT_DRIVER = DriverConfig()


@functools.lru_cache(maxsize=256)
def _gain_table_cached(payload_kg: float, geometry: Geometry) -> np.ndarray:
    params = make_params(payload_kg, geometry)
    gains = np.empty(GAIN_SPEEDS.size)
    guess = None
    for k, u in enumerate(GAIN_SPEEDS):
        sol = steady_turn(params, GAIN_DELTA, float(u), GAIN_MU, guess=guess)
        guess = sol["x"]
        gains[k] = sol["ay"] / GAIN_DELTA
    gains.setflags(write=False)
    return gains


def gain_table(payload_kg: float, geometry: Geometry | None = None) -> np.ndarray:
    """Steady-state gain a_y/delta [(m/s^2)/rad] of the model at ``GAIN_SPEEDS`` for a payload (cached)."""
    return _gain_table_cached(float(payload_kg), geometry or Geometry())


def steady_gain(speed: float, payload_kg: float, geometry: Geometry | None = None) -> float:
    """Steady-state gain a_y/delta at one speed [(m/s^2)/rad] (interpolated in the cached table)."""
    return float(np.interp(speed, GAIN_SPEEDS, gain_table(payload_kg, geometry)))


def pack_driver(driver: DriverConfig) -> np.ndarray:
    """Driver parameter vector for the kernels (gain-table grid included)."""
    d = np.zeros(K.ND)
    d[K.D_TP] = driver.preview_time_s
    d[K.D_TAU] = driver.steer_lag_s
    d[K.D_MAXD] = driver.max_steer_rad
    d[K.D_MAXR] = driver.max_steer_rate_rad_s
    d[K.D_GV0] = GAIN_SPEEDS[0]
    d[K.D_GDV] = GAIN_SPEEDS[1] - GAIN_SPEEDS[0]
    d[K.D_XP] = driver.preview_origin_m
    return d
