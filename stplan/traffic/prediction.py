"""Kinematic prediction of the neighbours and of the truck's lateral progress along a path.

Pure functions and small value types, written by hand (a few lines of kinematics no
library packages in this form):

* neighbours keep their measured acceleration for ``accel_time`` seconds and their speed
  afterwards, never reversing (a vehicle that brakes to a stop stays stopped) and never
  faster than their top speed (a heavy truck's speed limiter): the
  constant-acceleration / constant-velocity hybrid that is common in highway planners,
  which neither extrapolates a noisy acceleration for long nor ignores a braking vehicle;
* the truck drives along its reference path at its current speed; the lateral offset of
  its front bumper at road position ``x`` is the path's offset at ``x`` (the tractor is
  short against the path's length, so this first-order picture is within centimetres on
  the cluster's paths), and SUMO's footprint of the truck is one rectangle at the front
  bumper's lateral position (``docs/sumo_notes.md``);
* the acceleration a neighbour is predicted with is its *trend*, not SUMO's value of one
  step (:class:`AccelTrend`): SUMO's drivers dawdle at random every step (driver
  imperfection ``sigma``, up to about 1.3 m/s^2 for a passenger car), and one such sample
  extrapolated for seconds moves a predicted gap by several metres from one step to the
  next (seen in a sweep: a change started and was cancelled 0.05 s later, three times in a
  row). The trend is an exponential average over ``time_constant`` (1 s); braking harder
  than ``hard_brake`` (3 m/s^2, beyond any dawdling) counts at once;
* time to collision has one definition in the project, :func:`time_to_collision`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["travel", "time_to_collision", "PathProfile", "AccelTrend"]


def travel(v0: float, a0: float, t, accel_time: float, v_max: float = math.inf):
    """Distance travelled [m] and speed [m/s] at time(s) ``t`` [s] >= 0 of a predicted vehicle.

    Constant acceleration ``a0`` for ``accel_time`` seconds, then constant speed; the speed
    never goes below 0 (a stop is final) and an acceleration ends at ``v_max`` [m/s] (a
    vehicle already at or above it does not accelerate). ``t`` a float gives floats (the
    per-step policy calls it with one time: plain floats are several times faster than
    numpy there), an array gives arrays.
    """
    a = 0.0 if not math.isfinite(a0) else float(a0)
    if a > 0.0 and v_max < math.inf and v0 >= v_max:
        a = 0.0
    if isinstance(t, (float, int)):
        ta = min(t, accel_time)
        if a < 0.0:
            ta = min(ta, v0 / -a)  # it stops before the end of the acceleration phase
        elif a > 0.0:
            ta = min(ta, (v_max - v0) / a)  # it reaches its top speed (inf / a = inf without one)
        v_end = v0 + a * ta
        return v0 * ta + 0.5 * a * ta * ta + v_end * (t - ta), v_end
    t = np.asarray(t, dtype=float)
    ta = np.minimum(t, accel_time)
    if a < 0.0:
        ta = np.minimum(ta, v0 / -a)
    elif a > 0.0:
        ta = np.minimum(ta, (v_max - v0) / a)
    v_end = v0 + a * ta
    s = v0 * ta + 0.5 * a * ta * ta + v_end * (t - ta)
    return s, v_end + 0.0 * t


@dataclass
class AccelTrend:
    """Acceleration trends of the vehicles around the truck, one exponential average each.

    Parameters
    ----------
    dt : float
        Time between two updates (the simulation step) [s].
    time_constant : float
        Of the exponential average [s].
    hard_brake : float
        A measured deceleration beyond this [m/s^2] is taken at once, not averaged.
    """

    dt: float
    time_constant: float = 1.0
    hard_brake: float = 3.0

    def __post_init__(self):
        self._alpha = min(self.dt / self.time_constant, 1.0) if self.time_constant > 0.0 else 1.0
        self._avg: dict[str, float] = {}

    def update(self, samples: dict[str, float]) -> dict[str, float]:
        """Feed this step's measured accelerations (vehicle id -> m/s^2); the estimates to predict with.

        A vehicle seen for the first time starts from its measured value; one that is not in
        ``samples`` is forgotten (it left the sensing range).
        """
        old, a = self._avg, self._alpha
        new, out = {}, {}
        for vid, raw in samples.items():
            prev = old.get(vid)
            avg = raw if prev is None or not math.isfinite(prev) else prev + a * (raw - prev)
            new[vid] = avg
            out[vid] = raw if raw < -self.hard_brake else avg
        self._avg = new
        return out


def time_to_collision(gap: float, closing_speed: float) -> float:
    """Time to collision [s]: ``gap / closing_speed`` while the two close in, else inf.

    ``gap`` is bumper to bumper along the road [m], ``closing_speed`` the speed of the
    rear vehicle minus that of the front one [m/s]. Only meaningful for two vehicles
    whose bodies overlap laterally; a negative gap (they overlap longitudinally too, a
    contact) gives 0.
    """
    if not closing_speed > 1e-6 or not math.isfinite(gap):
        return math.inf
    return max(gap, 0.0) / closing_speed


@dataclass(frozen=True, eq=False)
class PathProfile:
    """Lateral progress of a rear-axle reference path, for timing questions.

    Parameters
    ----------
    x : ndarray
        Path x samples [m] (increasing).
    offset : ndarray
        ``|y - y_from|`` at the samples [m]; made non-decreasing here (an overshooting
        path counts as having reached its largest offset so far).
    """

    x: np.ndarray
    offset: np.ndarray

    @classmethod
    def of(cls, path, y_from: float) -> "PathProfile":
        off = np.maximum.accumulate(np.abs(np.asarray(path.y, dtype=float) - y_from))
        return cls(np.asarray(path.x, dtype=float), off)

    @property
    def x_end(self) -> float:
        return float(self.x[-1])

    @property
    def final_offset(self) -> float:
        return float(self.offset[-1])

    def x_at_offset(self, threshold: float) -> float:
        """Smallest x at which the offset reaches ``threshold`` [m] (inf if never)."""
        if threshold <= self.offset[0]:
            return float(self.x[0])
        i = int(np.searchsorted(self.offset, threshold))
        if i >= self.offset.size:
            return math.inf
        o0, o1 = self.offset[i - 1], self.offset[i]
        f = 0.0 if o1 <= o0 else (threshold - o0) / (o1 - o0)
        return float(self.x[i - 1] + f * (self.x[i] - self.x[i - 1]))

    def offset_at(self, x: float) -> float:
        """Offset at road position ``x`` [m] (0 before the path, the final offset after it)."""
        return float(np.interp(x, self.x, self.offset, left=0.0, right=float(self.offset[-1])))

    def time_to_offset(self, x_front: float, speed: float, threshold: float) -> float:
        """Seconds until a front bumper at ``x_front`` [m], driving at ``speed``, reaches ``threshold``."""
        x = self.x_at_offset(threshold)
        if not math.isfinite(x):
            return math.inf
        return max(x - x_front, 0.0) / max(speed, 1e-6)
