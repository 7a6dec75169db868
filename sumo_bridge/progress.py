"""The progress bar of ``stplan simulate``: simulated seconds up to the run's expected real end.

A run ends at the first of: ``simulation.duration_s`` after the truck's departure, the
truck's front ``ROAD_END_MARGIN`` metres before the end of the road, ``after_change_s``
after the lane change ends. A bar counting ``duration_s`` alone shows an ETA of hours for a
run that ends at the road end after a minute, so this one re-estimates its total while the
run goes: from the truck's position and speed (the road end), and from the end of the
lane change once it happened.

It watches the run from a thread and reads only what the loop records anyway (its rows and
events), so the loop itself carries no progress code.
"""
from __future__ import annotations

import math
import sys
import threading

from .record import RunRecord

__all__ = ["RunProgress", "expected_end_s"]

_PERIOD_S = 0.5  # refresh interval of the bar [s wall time]


def expected_end_s(sc, t_now: float, x_front: float, speed: float, change_end_s: float | None,
                   road_end_margin: float) -> float:
    """Expected simulated seconds from the truck's departure to the end of the run.

    Parameters
    ----------
    sc : Scenario
    t_now : float
        Simulated seconds since the departure.
    x_front : float
        Front-bumper position along the road [m] (NaN: unknown).
    speed : float
        Truck speed [m/s].
    change_end_s : float or None
        Time of the end of the lane change since the departure [s], when it has happened.
    road_end_margin : float
        The run stops this far before the end of the road [m].
    """
    end = float(sc.simulation.duration_s)
    if math.isfinite(x_front):
        remaining = sc.road.length_m - road_end_margin - x_front
        v = speed if speed > 0.5 else sc.ego.speed_mps
        end = min(end, t_now + max(remaining, 0.0) / v)
    if change_end_s is not None:
        end = min(end, change_end_s + sc.simulation.after_change_s)
    return max(end, t_now)


class RunProgress:
    """A tqdm bar in simulated seconds that follows a running run (a context manager).

    Parameters
    ----------
    rec
        The run's record (:class:`sumo_bridge.record.RunRecord`: its ``rows``, ``events`` and
        ``t_depart`` are read, never written).
    sc : Scenario
    road_end_margin : float
        See :func:`expected_end_s`.
    enabled : bool
        False: do nothing.
    """

    def __init__(self, rec: RunRecord, sc, road_end_margin: float, enabled: bool = True):
        self.rec, self.sc, self.margin, self.enabled = rec, sc, road_end_margin, enabled
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.bar = None

    def __enter__(self) -> "RunProgress":
        if not self.enabled:
            return self
        from tqdm import tqdm

        sc = self.sc
        self.bar = tqdm(total=round(float(sc.simulation.duration_s), 1), desc=f"{sc.name} [{sc.planner.name}, "
                        f"{sc.simulation.lateral_mode}]", unit="s", file=sys.stderr, leave=False,
                        bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s simulated [{elapsed}<{remaining}]")
        self._thread = threading.Thread(target=self._watch, name="stplan-progress", daemon=True)
        self._thread.start()
        return self

    def _state(self) -> tuple[float, float, float, float | None] | None:
        rec = self.rec
        rows = rec.rows
        t0 = rec.t_depart
        if not rows or not math.isfinite(t0):
            return None
        last = rows[-1]
        t_now = float(last.get("time", math.nan)) - t0
        x = float(last.get("front_x", math.nan))
        v = float(last.get("speed", math.nan))
        end = None
        for e in reversed(rec.events[-50:]):
            if e.get("event") == "lane_change_end" and e.get("time") is not None:
                end = float(e["time"]) - t0
                break
        return t_now, x, v if math.isfinite(v) else 0.0, end

    def _update(self) -> None:
        try:
            state = self._state()
        except (IndexError, KeyError, TypeError, ValueError):  # the loop is appending right now
            return
        if state is None or not math.isfinite(state[0]):
            return
        t_now, x, v, change_end = state
        total = expected_end_s(self.sc, t_now, x, v, change_end, self.margin)
        self.bar.total = round(total, 1)
        self.bar.n = round(min(t_now, total), 1)
        self.bar.refresh()

    def _watch(self) -> None:
        while not self._stop.wait(_PERIOD_S):
            self._update()

    def __exit__(self, exc_type, exc, tb) -> bool:
        if self._thread is not None:
            self._stop.set()
            self._thread.join(5.0)
        if self.bar is not None:
            self.bar.close()
        return False
