"""The roll model's values while SUMO drives the truck along a curve: steady cornering, tabulated.

Outside its manoeuvres the truck is driven by SUMO and the roll model is not integrated
(docs/architecture.md). On the straight road the model is then at an exact equilibrium,
straight running, with zero roll, LTR and yaw. On a curve it is in steady cornering, which
loads the outer wheels: a 40 t truck at 100 km/h on R = 800 m (0.098 g) already runs at an
LTR of about a third of its rollover threshold. The rows SUMO drives therefore carry the
model's steady-cornering values at the lane's curvature and the truck's speed
(:func:`stplan.vehicle.dynamics.steady_cornering`), so that a run's LTR_max includes what
the curve itself costs, and a manoeuvre's end is judged against steady cornering rather
than straight running.

The steady values are solved on a grid of lateral accelerations ``a_y = v^2 kappa`` per whole
metre per second of speed, when a speed is first met, and interpolated in both; the yaw
rates are exact (``v kappa``). Slowly changing curvature (clothoids of 150 m, 5 s at 100 km/h) is
quasi-steady for the model, whose roll and yaw modes settle within about a second.
"""
from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["Cornering", "A_Y_MAX"]

A_Y_MAX = 3.5  # largest lateral acceleration tabulated [m/s^2] (0.36 g: above a loaded truck's rollover threshold)
_N = 29  # grid points over [-A_Y_MAX, A_Y_MAX]
_KEYS = ("ltr_tractor", "ltr_trailer", "ltr_total", "ltr_rear_axle", "steer", "articulation", "roll_tractor",
         "roll_trailer", "lat_acc", "lat_acc_trailer")


@functools.lru_cache(maxsize=256)
def _table(payload_kg: float, mu: float, speed: float, payload_cg_m: float | None) -> tuple[np.ndarray, dict]:
    from stplan.errors import SimulationError
    from stplan.vehicle.dynamics import steady_cornering
    from stplan.vehicle.params import make_params

    params = make_params(payload_kg, payload_cg_m=payload_cg_m)
    grid = np.linspace(-A_Y_MAX, A_Y_MAX, _N)
    cols = {k: np.full(_N, np.nan) for k in _KEYS}
    for i, a in enumerate(grid):
        if a == 0.0:
            for k in _KEYS:
                cols[k][i] = 0.0
            continue
        try:
            out = steady_cornering(params, a / (speed * speed), speed, mu)
        except SimulationError:
            continue  # past the rollover or friction limit: no steady turn (NaN, LTR 1 below)
        vals = dict(ltr_tractor=out["ltr_tractor"], ltr_trailer=out["ltr_trailer"], ltr_total=out["ltr_total"],
                    ltr_rear_axle=out["ltr_axle"][-1], steer=out["delta"], articulation=out["gamma"],
                    roll_tractor=out["phi1"], roll_trailer=out["phi2"], lat_acc=out["ay_tractor"],
                    lat_acc_trailer=out["ay_trailer"])
        for k in _KEYS:
            cols[k][i] = float(vals[k])
    return grid, cols


class Cornering:
    """Steady-cornering values of one truck (payload, friction) on any curvature and speed.

    The values are tabulated over lateral acceleration per whole metre per second of speed,
    lazily (29 steady turns the first time a speed is met), and interpolated in both: the
    steering and articulation angles have a kinematic part that follows the curvature, not
    the lateral acceleration, so one speed's table does not serve another.

    Parameters
    ----------
    payload_kg, mu
        The truck [kg] and the friction [-].
    payload_cg_m
        Payload CG height [m] (None: the default rule).
    steering_ratio
        Steering-wheel / road-wheel angle [-]; None: the roll model's
        (:attr:`stplan.vehicle.params.Geometry.steering_ratio`).
    """

    def __init__(self, payload_kg: float, mu: float, payload_cg_m: float | None = None, steering_ratio: float | None = None):
        if steering_ratio is None:
            from stplan.vehicle.params import Geometry  # the tables' own parameters come from there too

            steering_ratio = Geometry().steering_ratio
        self.key = (float(payload_kg), float(mu), payload_cg_m)
        self.ratio = float(steering_ratio)

    def _row(self, speed: float, a: float) -> dict[str, float]:
        """Linear interpolation in the speed's table (plain floats: this runs every SUMO step on a curve)."""
        grid, cols = _table(self.key[0], self.key[1], float(speed), self.key[2])
        u = min(max((a - grid[0]) / (grid[1] - grid[0]), 0.0), _N - 1.0)
        k = min(int(u), _N - 2)
        w = u - k
        return {name: (1.0 - w) * float(v[k]) + w * float(v[k + 1]) for name, v in cols.items()}

    def at(self, curvature: float, speed: float) -> dict[str, float]:
        """The steady values at the rear axle's path ``curvature`` [1/m] and ``speed`` [m/s]."""
        a = speed * speed * curvature
        lo = max(math.floor(speed), 1.0)
        w = min(max(speed - lo, 0.0), 1.0)
        r0 = self._row(lo, lo * lo * curvature)
        r1 = self._row(lo + 1.0, (lo + 1.0) ** 2 * curvature) if w > 0.0 else r0
        out = {k: (1.0 - w) * r0[k] + w * r1[k] for k in r0}
        if abs(a) > A_Y_MAX or any(math.isnan(v) for v in out.values()):
            out = {k: math.copysign(1.0, a) if k.startswith("ltr") else math.nan for k in _KEYS}
        out["yaw_rate"] = out["yaw_rate_trailer"] = speed * curvature
        out["steer_wheel_deg"] = math.degrees(out["steer"] * self.ratio)
        out["ltr_max_abs"] = min(max(abs(out["ltr_tractor"]), abs(out["ltr_trailer"]), abs(out["ltr_total"])), 1.0)
        return out
