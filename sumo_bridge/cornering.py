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

The steady values depend on the lateral acceleration ``a_y = v^2 kappa`` almost alone (the
tyre slips scale with it, the load transfer follows it), so they are solved once per run on
a grid of lateral accelerations at the set speed and interpolated; the yaw rates are exact
(``v kappa``). Slowly changing curvature (clothoids of 150 m, 5 s at 100 km/h) is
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


@functools.lru_cache(maxsize=32)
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
    """Steady-cornering values of one truck (payload, friction, set speed) on any curvature.

    Parameters
    ----------
    payload_kg, mu, speed
        The truck [kg], the friction [-], the speed the table is solved at [m/s].
    payload_cg_m
        Payload CG height [m] (None: the default rule).
    steering_ratio
        Steering-wheel / road-wheel angle [-].
    """

    def __init__(self, payload_kg: float, mu: float, speed: float, payload_cg_m: float | None = None,
                 steering_ratio: float = 25.0):
        self.grid, self.cols = _table(float(payload_kg), float(mu), round(float(speed), 3), payload_cg_m)
        self.ratio = float(steering_ratio)

    def at(self, curvature: float, speed: float) -> dict[str, float]:
        """The steady values at the rear axle's path ``curvature`` [1/m] and ``speed`` [m/s]."""
        a = speed * speed * curvature
        out = {k: float(np.interp(a, self.grid, v)) for k, v in self.cols.items()}
        if abs(a) > A_Y_MAX or any(math.isnan(v) for v in out.values()):
            out = {k: math.copysign(1.0, a) if k.startswith("ltr") else math.nan for k in _KEYS}
        out["yaw_rate"] = out["yaw_rate_trailer"] = speed * curvature
        out["steer_wheel_deg"] = math.degrees(out["steer"] * self.ratio)
        out["ltr_max_abs"] = min(max(abs(out["ltr_tractor"]), abs(out["ltr_trailer"]), abs(out["ltr_total"])), 1.0)
        return out
