"""The planning services the policy calls: lane-change plans and roll-checked abort paths.

* :class:`PathSource` gives the scenario planner's candidates at one speed: the stplan
  cluster judged by the roll-stability boundary (surrogate or physics), the same without
  the boundary (``stplan-unconstrained``), or one baseline path (``sigmoid``,
  ``quintic``).
* :class:`PlanService` wraps it for :func:`stplan.traffic.step`: plans are made at the
  truck's speed rounded *up* to ``plan_speed_step`` (LTR grows with speed, so the verdict is
  conservative for the speed actually driven) and cached per rounded speed.
* :class:`AbortPaths` plans an abort back to the origin lane from the truck's current state
  and admits it only if the roll model, started from a copy of that state, keeps every
  LTR below the boundary and the rear axle within the tracking limit: an abort is a plan
  like any other (``docs/traffic_policy.md``).

None of this imports SUMO: the co-simulation (``sumo_bridge``) only constructs them, with
the scenario's planner settings and the road it built.
"""
from __future__ import annotations

import math
import time as _time
import warnings
from functools import partial
from pathlib import Path
from typing import Any

from stplan.errors import InputError, SimulationError
from stplan.traffic import AbortResult, PathOption, PlanResult
from stplan.transitions import lane_stretch, quintic_transition, stretched, with_straight_tail

__all__ = ["PathSource", "PlanService", "AbortPaths", "surrogate_available"]


def surrogate_available(path: str) -> bool:
    """Whether a surrogate artefact can be used (the named one, or the shipped one)."""
    if path:
        return Path(path).exists()
    try:
        from stplan.stability import shipped_model_available
    except ImportError:
        return False
    try:
        return bool(shipped_model_available())
    except Exception:  # noqa: BLE001 - a broken artefact means "not available" here
        return False


def _surrogate_record(model, path) -> dict:
    """What identifies the surrogate a run used (its versions.json ``artefacts.surrogate``)."""
    meta, training = model.meta, model.meta.get("training", {})
    return {"path": path or "shipped", "onnx_sha256": meta.get("onnx_sha256"), "weights_sha256": meta.get("weights_sha256"),
            "created_utc": meta.get("created_utc"), "seed": training.get("config", {}).get("seed"),
            "cpu_capability": training.get("cpu_capability"), "roll_model_hash": model.roll_model_hash,
            "q": model.q, "q_edges": list(model.q_edges), "q_bins": list(model.q_bins),
            "recalibrated_utc": meta.get("recalibration", {}).get("created_utc"),
            "failure_threshold": model.failure_threshold, "threshold": model.threshold}


class PathSource:
    """The scenario planner's candidates at one speed.

    Parameters
    ----------
    planner : sumo_bridge.scenario.PlannerConfig
        (or any object with its fields: name, cluster, boundary, surrogate)
    lateral_offset : float
        Signed offset of the target-lane centre from the origin-lane centre [m].
    """

    def __init__(self, planner, lateral_offset: float, payload_cg_m: float | None = None, curved: bool = False,
                 origin_offset: float = 0.0):
        self.cfg = planner
        self.curved = bool(curved)  # the road curves: the boundary must know the road's curvature
        self.origin_offset = float(origin_offset)  # origin lane centre's offset from the reference line [m]
        self.payload_cg_m = payload_cg_m  # None: the default payload rule
        self.name = planner.name
        self.offset = float(lateral_offset)
        self.planner = None
        self.boundary_name = "none"
        self.artefacts: dict[str, Any] = {}
        self.notes: list[str] = []
        if self.name in ("stplan", "stplan-unconstrained"):
            self._make_planner()

    def _make_planner(self) -> None:
        from stplan.cluster import load_cluster
        from stplan.planner import Planner

        cfg = self.cfg
        cluster = load_cluster(cfg.cluster or None)
        self.artefacts["cluster"] = {"path": cfg.cluster or "shipped",
                                     **{k: cluster.metadata.get(k) for k in ("npz_sha256", "created_utc", "stplan_version",
                                                                             "settings") if k in cluster.metadata}}
        if self.name == "stplan-unconstrained":
            boundary = "unconstrained"
        else:
            boundary = cfg.boundary
            if boundary == "auto":
                # the surrogate learnt LTR_max per weight ratio of the shipped cluster: it is only
                # valid for that cluster (or for a surrogate the scenario names explicitly)
                # (a payload CG other than the default rule's needs a surrogate with the CG input: checked
                # once the model is loaded, _make_boundary)
                usable = cfg.surrogate or not cfg.cluster
                boundary = "surrogate" if usable and surrogate_available(cfg.surrogate) else "physics"
        self.planner = Planner(cluster=cluster, boundary=self._make_boundary(boundary, auto=cfg.boundary == "auto"))
        base = float(cluster.lateral_offset)
        self._use = math.copysign(base, self.offset)
        self._scale = self.offset / self._use

    def _make_boundary(self, boundary: str, auto: bool):
        """The roll-stability boundary object.

        The surrogate gets the physics boundary as its fallback for conditions outside its
        training ranges (in traffic the truck may have slowed below them). With ``auto``, a
        surrogate trained on another version of the roll model (RollModelMismatchWarning), or
        one without a road-curvature input on a curved road, is not used: the physics boundary
        is, and the run's versions.json says why.
        """
        from stplan.planner import make_boundary

        cg = self.payload_cg_m
        try:
            if boundary != "surrogate":
                self.boundary_name = boundary
                return make_boundary(boundary, **({"payload_cg_m": cg} if boundary == "physics" else {}))
            kwargs = {"fallback": make_boundary("physics", **({"payload_cg_m": cg} if cg is not None else {})),
                      **({"payload_cg_m": cg} if cg is not None else {})}
            if self.cfg.surrogate:
                kwargs["model"] = self.cfg.surrogate
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                made = make_boundary("surrogate", **kwargs)
            stale = [w for w in caught if type(w.message).__name__ == "RollModelMismatchWarning"]
            for w in caught:
                if w not in stale or not auto:
                    warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
            if stale and auto:
                self.notes.append(f"surrogate not used: {' '.join(str(stale[0].message).split())}")
                self.boundary_name = "physics"
                return make_boundary("physics")
            if cg is not None and not made.takes_cg:
                if not auto:
                    raise InputError("ego.payload_cg_m: this surrogate knows only the default payload CG (it has no "
                                     "CG input); use planner.boundary = \"physics\" (or \"auto\")")
                self.notes.append("surrogate not used: it has no payload-CG input and ego.payload_cg_m is set")
                self.boundary_name = "physics"
                return make_boundary("physics", payload_cg_m=cg)
            if auto and self.curved and "kappa_rel" not in tuple(made.model.meta.get("features", ())):
                # a surrogate without the road curvature among its inputs cannot judge a change on a curve
                self.notes.append("surrogate not used: it has no road-curvature input and the road curves")
                self.boundary_name = "physics"
                return make_boundary("physics")
            self.boundary_name = "surrogate"
            self.artefacts["surrogate"] = _surrogate_record(made.model, self.cfg.surrogate)
            return made
        except ImportError as exc:
            raise SimulationError(f"planner {self.name!r}: the {boundary} boundary is not available ({exc})") from None

    def boundary_used(self) -> tuple[str, int] | None:
        """Who judged the candidates of the run, and how many went to the fallback (None: no surrogate)."""
        boundary = self.planner.boundary if self.planner is not None else None
        used = getattr(boundary, "used", None)  # the surrogate's; the other boundaries have one judge
        if used is None:
            return None
        return used(), int(boundary.judged.get("fallback", 0))

    def candidates(self, mu: float, speed: float, payload_kg: float,
                   road_curvature: tuple[float, ...] = (0.0,)) -> tuple[list[PathOption], dict]:
        """Feasible options (canonical frame, cheapest first) and the plan's record for the events.

        ``road_curvature``: the road's curvatures over the stretch the change covers [1/m]; a
        candidate is feasible only where it is at each of them (the range's ends suffice: LTR
        is monotonic in the curve's lateral acceleration).
        """
        if self.planner is None:
            from stplan import baselines

            path = getattr(baselines, f"{self.name}_path")(speed=speed, lateral_offset=self.offset)
            path = stretched(path, self._stretch(road_curvature))  # its length along the origin lane, as stplan's
            return [PathOption.of(0, path, 0.0)], {"boundary": "none", "path": path.summary()}
        # the option the policy commits is checked then (PathOption.check), not the plan's cheapest now:
        # the policy may take a longer one that fits the gap, and most plans are never committed
        plan = self.planner.plan(mu, speed, payload_kg, lateral_offset=self._use, road_curvature=road_curvature, check=False)
        info = plan.to_dict()
        paths = plan.paths
        if not math.isclose(self._scale, 1.0, rel_tol=1e-6):
            # another lane width: keep the candidate shapes and scale them laterally
            from stplan.path import ReferencePath

            paths = tuple(ReferencePath.from_xy(p.x, p.y * self._scale, name=p.name,
                                                params={**p.params, "lateral_scale": self._scale}) for p in paths)
        feasible = [c for c in plan.candidates if c.feasible]
        feasible.sort(key=lambda c: c.cost["total"])
        stretch = self._stretch(road_curvature)
        checked = self.planner.checker_for(plan.boundary) is not None
        return [PathOption.of(c.index, stretched(paths[c.index], stretch), c.cost["total"],
                              partial(self._check, c.index, mu, speed, payload_kg, road_curvature) if checked else None)
                for c in feasible], info

    def _check(self, index: int, mu: float, speed: float, payload_kg: float, road_curvature) -> dict:
        """The roll model's check of candidate ``index`` at the plan's conditions (memoised by the planner's PlanCheck)."""
        return self.planner.check_candidate(index, mu, speed, payload_kg, lateral_offset=self._use,
                                            road_curvature=road_curvature).to_dict()

    def check_stats(self) -> dict | None:
        """The plan-level checks of the run: made, rejected, wall time (None: no check, a physics or no boundary)."""
        checker = None if self.planner is None else self.planner.checker
        return None if checker is None else checker.stats()

    def _stretch(self, road_curvature) -> float:
        """Stations of the road's reference line per metre along the origin lane's centre.

        The boundary judged each candidate on an arc of the origin lane centre's curvature
        kappa, its x the arc length along that line; the bridge lays paths over the stations
        of the road's reference line (its left edge, ``origin_offset`` to the left of the lane
        centre), which run ``1 + kappa * origin_offset`` times as fast in a curve. Stretching
        the path by that keeps the driven path the judged one (1.2 % on R = 800 m from lane 0).
        """
        return lane_stretch(road_curvature, self.origin_offset)

    def feasible_speed(self, mu: float, speed: float, payload_kg: float,
                       road_curvature: tuple[float, ...] = (0.0,)) -> tuple[float, str]:
        """(highest speed below ``speed`` with a feasible candidate [m/s] or nan, why) (stplan planners only)."""
        if self.planner is None:
            return math.nan, ""
        choice = self.planner.plan_speed(mu, speed, payload_kg, lateral_offset=self._use,
                                         road_curvature=road_curvature).speed_choice
        return (math.nan if choice.speed is None else float(choice.speed)), choice.describe()


CURVATURE_STEP = 2.5e-5  # grid of the curvatures plans are cached at [1/m] (2 % of R = 800 m)


def _quantised(road_curvature) -> tuple[float, ...]:
    """The curvature range widened outwards to the :data:`CURVATURE_STEP` grid (a cache key).

    On a clothoid the range over the stretch ahead changes every step; judging the change
    at the grid points just outside it keeps the verdict conservative (the candidate must be
    feasible at both) and lets several steps share one plan. A single curvature (an arc) is
    kept as it is.
    """
    k = [float(v) for v in road_curvature]
    lo, hi = min(k), max(k)
    if lo == hi:  # an arc (or the straight road): judged at its own curvature
        return (lo,)
    q = CURVATURE_STEP
    lo = math.floor(lo / q + 1e-9) * q if lo != 0.0 else 0.0
    hi = math.ceil(hi / q - 1e-9) * q if hi != 0.0 else 0.0
    return (round(lo, 9),) if lo == hi else (round(lo, 9), round(hi, 9))


class PlanService:
    """Callable ``(speed, road_curvature) -> PlanResult`` for the policy, cached per rounded-up speed and curvature."""

    def __init__(self, source: PathSource, mu: float, payload_kg: float, step: float, driver):
        self.source, self.mu, self.payload_kg = source, float(mu), float(payload_kg)
        self.step = float(step)
        self.driver = driver
        self._cache: dict[tuple, tuple[list[PathOption], dict, str, float]] = {}
        self.calls = 0
        self.compute_s = 0.0

    def planned_speed(self, speed: float) -> float:
        return math.ceil(speed / self.step - 1e-9) * self.step if self.step > 0 else float(speed)

    def __call__(self, speed: float, road_curvature: tuple[float, ...]) -> PlanResult:
        """The plan at ``speed`` [m/s] for a change judged at ``road_curvature`` [1/m].

        ``road_curvature``: the road's curvatures over the stretch a change starting now would
        cover (:attr:`stplan.traffic.StepInput.road_curvature`; ``(0.0,)`` on the straight road).
        """
        from stplan.vehicle import lead_in

        v_plan = round(self.planned_speed(speed), 6)
        kappa = _quantised(road_curvature)
        hit = self._cache.get((v_plan, kappa))
        if hit is None:
            t0 = _time.perf_counter()
            options, info = self.source.candidates(self.mu, v_plan, self.payload_kg, kappa)
            reason, slow_to = "", math.nan
            if not options:
                slow_to, why = self._slow_to(v_plan, kappa)
                reason = f"no candidate inside the roll-stability boundary ({why})" if why else \
                    "no candidate inside the roll-stability boundary"
            dt = _time.perf_counter() - t0
            info = {**info, "compute_s": dt, "speed": v_plan}
            hit = (options, info, reason, slow_to)
            self._cache[(v_plan, kappa)] = hit
            self.calls += 1
            self.compute_s += dt
        options, info, reason, slow_to = hit
        return PlanResult(v_plan, lead_in(speed, self.driver), tuple(options), reason, info, slow_to)

    def _slow_to(self, v_plan: float, kappa: tuple[float, ...]) -> tuple[float, str]:
        """The speed to slow to for a feasible change, on the plan grid (rounded down), and why."""
        v, why = self.source.feasible_speed(self.mu, v_plan, self.payload_kg, kappa)
        if not math.isfinite(v) or self.step <= 0:
            return v, why
        # plans are made at the speed rounded up to the grid: slow to a grid speed at or below v
        return math.floor(v / self.step + 1e-9) * self.step, why


class AbortPaths:
    """Roll-checked abort-back paths from the truck's current state.

    Parameters
    ----------
    truck : stplan.vehicle.TruckModel
        The truck being driven (copied, never changed).
    threshold : float
        LTR boundary on max(|LTR tractor|, |trailer|, |whole vehicle|) [-].
    tracking_limit : float
        Largest rear-axle cross-track error [m].
    durations : tuple of float
        Abort lengths tried, in seconds of travel at the current speed (shortest first).
    settle_s : float
        Simulated time after the abort path ends [s].
    step : float
        Step of the what-if run [s] (the SUMO step).
    road : stplan.road.RoadReference, optional
        The road's reference line on a curved road: the paths are offsets over its stations.
    """

    def __init__(self, truck, threshold: float, tracking_limit: float, durations=(3.0, 4.0, 5.0, 6.5),
                 settle_s: float = 3.0, step: float = 0.05, road=None):
        self.truck = truck
        self.road = road  # the road reference on a curved road (paths are offsets over its stations); None: straight
        self.step = float(step)
        self.threshold = float(threshold)
        self.tracking_limit = float(tracking_limit)
        self.durations = tuple(durations)
        self.settle_s = float(settle_s)

    def __call__(self, man, truck_now, t: float) -> AbortResult:
        """The abort path from the truck's state back to ``man``'s origin lane, and every candidate tried.

        The durations are tried shortest first until one is inside the boundary; the result's
        path is None when none is. ``truck_now`` and ``t`` are the policy's (unused: the roll
        model's own state is the start).
        """
        st = self.truck.state()
        x0, v = (st.x if self.road is None else st.station), max(man.speed, 1.0)
        y0 = float(man.path.y_at(x0))
        slope = math.tan(float(man.path.heading_at(x0)))
        curv = float(man.path.curvature_at(x0)) * (1.0 + slope * slope) ** 1.5
        tried = []
        for dur in self.durations:
            length = max(dur * v, 30.0)
            back = quintic_transition(x0, y0, slope, curv, man.y_from, length)
            rec = self._simulate(back, v, length / v + self.settle_s)
            tried.append({"duration_s": dur, "length_m": length, **rec})
            if rec["feasible"]:
                break
        return AbortResult(back if tried and tried[-1]["feasible"] else None, tuple(tried))

    def _simulate(self, back, v: float, horizon: float) -> dict:
        """Drive a copy of the truck along ``back`` for ``horizon`` seconds; its extremes and verdict.

        The copy advances in the loop's own steps: the model checks its terminal events and
        updates its extremes at the end of each call, so one long call would miss the peaks.
        """
        twin = self.truck.copy()
        if self.road is None:
            twin.set_path(with_straight_tail(back))
        else:
            twin.set_path(with_straight_tail(back), road=self.road)
        ltr = xt = 0.0
        status = "ok"
        for _ in range(max(int(math.ceil(horizon / self.step)), 1)):
            st = twin.advance(self.step, v)
            ltr = max(ltr, abs(st.ltr_tractor), abs(st.ltr_trailer), abs(st.ltr_total))
            xt = max(xt, abs(st.cross_track))
            status = st.status
            if status != "ok" or ltr >= self.threshold or xt > self.tracking_limit:
                break
        ok = status == "ok" and ltr < self.threshold and xt <= self.tracking_limit
        return {"ltr_max": min(ltr, 1.0), "cross_track_m": xt, "status": status, "feasible": ok}
