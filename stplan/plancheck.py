"""The plan-level guarantee: a chosen candidate is driven in the roll model before it is committed.

Why (docs/stability.md#the-plan-level-guarantee): a learnt boundary that is right for 99.9 %
of the candidates can still be wrong for many *plans*, because the cost and the speed search
choose the fastest, cheapest candidate whose bound is just below 0.9, where the regression's
error is largest. Measured on 832 unseen conditions before this check: 4.5 % of the chosen
plans exceeded LTR_max 0.9 in the roll model the surrogate stands for. So the planner asks the
surrogate for the verdict on every candidate (fast, ~1 ms for 23), then drives only the one it
is about to choose through the physics boundary at the same conditions (a few ms); when the
roll model rejects it, the next cheapest candidate is checked, and so on. The speed search
calls the planner at each speed, so it only ever settles on a speed whose chosen candidate
passed the check: it accounts for its own selection.

:class:`PlanCheck` memoises the checks (a plan call in traffic is repeated every step at the
same conditions) and counts their number, rejections and time, which the planner and the
co-simulation report. Nothing here is a library's: the physics boundary is the project's own
roll model (:class:`stplan.vehicle.PhysicsBoundary`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

__all__ = ["CheckResult", "PlanCheck", "make_check", "check_stats"]


@dataclass(frozen=True)
class CheckResult:
    """The roll model's verdict on one candidate at the plan's conditions."""

    index: int  # candidate index in the cluster
    ok: bool  # LTR_max < threshold and the run ended ok (no wheel lift, rollover, jackknife, off path) at every curvature
    ltr_max: float  # largest of tractor, trailer and whole-vehicle |LTR| over the run [-] (1 for a failed run)
    status: str  # the roll model's end status ("ok", "off_path", "rollover", ...); the first not ok of several curvatures
    seconds: float  # wall time of the check [s] (0 when it came from the memo)

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return {"index": self.index, "ok": self.ok, "ltr_max": float(self.ltr_max), "status": self.status,
                "seconds": float(self.seconds)}


class PlanCheck:
    """Memoised roll-model check of single candidates (the plan-level guarantee).

    Parameters
    ----------
    physics : stplan.vehicle.PhysicsBoundary, optional
        The boundary that drives a candidate (default: the default driver, the default payload CG).
    max_memo : int
        Checks kept; the memo is emptied when it is full.
    """

    def __init__(self, physics: Any = None, max_memo: int = 20_000):
        if physics is None:
            from stplan.vehicle.boundary import PhysicsBoundary

            physics = PhysicsBoundary()
        self.physics = physics
        self.max_memo = int(max_memo)
        self._memo: dict[tuple, CheckResult] = {}
        self.calls = 0  # checks simulated (memo hits not counted)
        self.rejected = 0  # of those, rejected by the roll model
        self.seconds = 0.0  # wall time of the simulated checks [s]

    def check(self, path, index: int, mu: float, speed: float, payload_kg: float,
              curvatures: Sequence[float] = (0.0,)) -> CheckResult:
        """Drive ``path`` (candidate ``index``, canonical frame) at constant ``speed`` [m/s] on each road curvature.

        ``curvatures`` [1/m] are in the path's own frame (+ = the road turns left), as the
        boundary's ``road_curvature``; the candidate passes only if it passes at every one.
        """
        key = (int(index), float(mu), float(speed), float(payload_kg), tuple(float(k) for k in curvatures))
        hit = self._memo.get(key)
        if hit is not None:
            return CheckResult(hit.index, hit.ok, hit.ltr_max, hit.status, 0.0)
        t0 = time.perf_counter()
        ltr, status, ok = 0.0, "ok", True
        for k in key[4]:
            res = self.physics.simulate([path], mu, speed, payload_kg, road_curvature=k)
            run_status, run_ltr = str(res.status[0]), float(np.nan_to_num(np.asarray(res.ltr_max, dtype=float)[0], nan=1.0))
            ok = ok and bool(self.physics.verdict(res).feasible[0])  # the physics boundary's own rule
            ltr = max(ltr, min(run_ltr, 1.0) if run_status == "ok" else 1.0)  # a failed run counts as 1, as in the dataset
            if status == "ok" and run_status != "ok":
                status = run_status
        dt = time.perf_counter() - t0
        out = CheckResult(int(index), ok, ltr, status, dt)
        if len(self._memo) >= self.max_memo:
            self._memo.clear()
        self._memo[key] = out
        self.calls += 1
        self.rejected += int(not out.ok)
        self.seconds += dt
        return out

    def stats(self) -> dict:
        """Checks simulated, rejected, their wall time [s] and mean time per check [ms]."""
        return check_stats(self.calls, self.rejected, self.seconds)


def check_stats(checks: int, rejected: int, seconds: float) -> dict:
    """The stats of :meth:`PlanCheck.stats` from its counts (of one checker, or summed over several)."""
    mean = 1e3 * seconds / checks if checks else math.nan
    return {"checks": checks, "rejected": rejected, "seconds": seconds, "ms_per_check": mean}


def make_check(check, boundary) -> PlanCheck | None:
    """The planner's check: ``"auto"`` checks a learnt boundary's choice, a physics or no boundary's not.

    ``check`` is ``"auto"``, ``True`` (always check), ``False`` / ``None`` (never), or a
    :class:`PlanCheck` to share. ``"auto"`` uses the boundary's own physics fallback when it has
    one (the same driver and payload CG), else the default physics boundary; the physics and the
    unconstrained boundary need no check (the first is the roll model itself, the second says
    it has no boundary).
    """
    if isinstance(check, PlanCheck):
        return check
    if check is None or check is False:
        return None
    if check == "auto" and getattr(boundary, "name", "") in ("physics", "unconstrained"):
        return None
    if check not in ("auto", True):
        from stplan.errors import InputError

        raise InputError(f"check must be 'auto', True, False or a PlanCheck, got {check!r}")
    fallback = getattr(boundary, "fallback", None)
    return PlanCheck(fallback if getattr(fallback, "name", "") == "physics" and hasattr(fallback, "verdict") else None)
