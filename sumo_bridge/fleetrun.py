"""The automated trucks of the flow in a run: adoption, one controller each, leaving, their rows.

docs/fleet.md is the design. With ``traffic.automated_truck_share`` above 0, a flow truck
(``bg_truck``) that :func:`sumo_bridge.fleet.is_automated` selects is *adopted* when it departs
(or, when it is on the road at the run's start, at the first step its follower leaves room
for the longer footprint):

1. its set speed is read from SUMO before anything changes: ``min(vType maxSpeed, lane limit x
   speed factor)``;
2. it gets the roll model's footprint and the ego type's driving parameters (braking of its
   payload on the road, no driver imperfection, speed factor 1);
3. a :class:`~sumo_bridge.controller.PolicyTruck` is made for it from a
   :class:`~sumo_bridge.truckspec.TruckSpec` (payload drawn by
   :func:`~sumo_bridge.fleet.fleet_payload_t`, CG by the default rule), with its own observer of
   every lane and its own :class:`~sumo_bridge.record.RunRecord`, whose events go to the run's
   event log with ``truck=<id>``.

Its requests: a change to the lane on its left past a slower leader, from the leftmost lane one
to its right; after each completed change (or evasion) the next request is made from the lane it
is in (:meth:`~sumo_bridge.controller.PolicyTruck.retarget`). A truck is *finished* when its
front is within ``ROAD_END_MARGIN`` of the road's end with no manoeuvre under way, when it
leaves the simulation, collides, or its roll model ends (rollover, jackknife, loss of path: it
is then taken off the road). Fleet trucks write no per-step rows: each step folds its LTR,
wheel lift and TTC into its :class:`Tally`, and its row of ``trucks.parquet``
(:data:`sumo_bridge.fleet.TRUCK_COLUMNS`) is made when it is finished.

Not yet here (docs/fleet.md, the order of the steps): the ``sumo`` planner's fleet, the
reservation of a target-lane gap between trucks that start in the same step, the batched roll
models and observation, and SUMO's SSM device on fleet trucks.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from .controller import PolicyTruck, make_truck
from .demand import BG_TRUCK_TYPE
from .fleet import TRUCK_COLUMNS, add_conflicts, fleet_payload_t, is_automated
from .record import RunRecord, describe_collision
from .setup import RunSetup
from .truckparts import ROAD_END_MARGIN, observer_of, path_source
from .truckspec import TruckSpec

__all__ = ["Fleet", "Tally", "TRUCK_COLUMNS", "fleet_target", "set_speed"]

def fleet_target(lane: int, n_lanes: int) -> int:
    """The lane a fleet truck in ``lane`` asks to change to: the one on its left, from the leftmost its right."""
    if n_lanes < 2:
        raise ValueError("a fleet truck needs a road of at least two lanes")
    return lane + 1 if lane + 1 < n_lanes else lane - 1


def set_speed(type_max_mps: float, lane_limit_mps: float, speed_factor: float) -> float:
    """A flow truck's own set speed [m/s]: its type's top speed or the lane's limit times its speed factor."""
    return min(float(type_max_mps), float(lane_limit_mps) * float(speed_factor))


def give_footprint(api, setup: RunSetup, spec: TruckSpec, sumo_driven: bool = False) -> None:
    """An adopted truck's SUMO parameters: the roll model's footprint and the ego type's driving.

    ``sumo_driven``: SUMO drives it (a benchmark's plain run, the ``sumo`` comparison): it may
    brake up to its capacity and cruises at its set speed, as the ego type of the ``sumo`` planner.
    """
    v, geom, pol, vid = api.vehicle, setup.geom, setup.sc.policy, spec.vid
    cap = spec.brake_capacity
    decel = min(pol.service_decel_mps2, cap)
    v.setLength(vid, geom.length)
    v.setWidth(vid, geom.width)
    v.setMinGap(vid, 2.5)
    v.setAccel(vid, 1.1)
    v.setDecel(vid, decel)
    # the policy takes the brakes beyond service braking (as for the ego); SUMO alone brakes up to the capacity
    v.setEmergencyDecel(vid, cap if sumo_driven else decel)
    v.setApparentDecel(vid, decel)
    v.setTau(vid, 1.0)
    v.setImperfection(vid, 0.0)
    v.setSpeedFactor(vid, 1.0)
    v.setMaxSpeed(vid, spec.speed_mps if sumo_driven else max(40.0, spec.speed_mps + 5.0))
    if setup.sc.simulation.lateral_mode == "sublane" and not sumo_driven:
        v.setParameter(vid, "laneChangeModel.lcSublane", "0")


def fleet_spec(api, setup: RunSetup, vid: str) -> TruckSpec:
    """The spec of the flow truck ``vid`` as it is now: its lane, set speed (read before anything is changed)
    and drawn payload (:func:`~sumo_bridge.fleet.fleet_payload_t`), the road's mu, the default CG rule."""
    from stplan.units import t_to_kg

    sc, v = setup.sc, api.vehicle
    lane = int(v.getLaneIndex(vid))
    speed = set_speed(v.getMaxSpeed(vid), api.lane.getMaxSpeed(v.getLaneID(vid)), v.getSpeedFactor(vid))
    low, high = sc.traffic.automated_payload_range_t(sc.ego.payload_t)
    payload = t_to_kg(fleet_payload_t(vid, int(sc.simulation.seed), low, high))
    return TruckSpec(vid, payload, None, float(sc.ego.mu), speed, lane, fleet_target(lane, setup.net.lanes), role="fleet")


@dataclass
class Tally:
    """What a fleet truck's steps add up to (folded each step; no rows are kept)."""

    ltr_max: float = 0.0  # [-]
    wheel_lift: bool = False
    min_ttc_s: float = math.inf  # [s]

    def add(self, cols: dict[str, Any], ttc: float) -> None:
        """One step: the roll model's columns (``ltr_*``, ``wheel_lift``) and the observation's TTC [s]."""
        ltr = max(abs(cols.get("ltr_tractor", 0.0)), abs(cols.get("ltr_trailer", 0.0)), abs(cols.get("ltr_total", 0.0)))
        self.ltr_max = max(self.ltr_max, min(float(ltr), 1.0))
        self.wheel_lift = self.wheel_lift or bool(cols.get("wheel_lift", False))
        if math.isfinite(ttc):
            self.min_ttc_s = min(self.min_ttc_s, float(ttc))


@dataclass
class FleetTruck:
    """One adopted truck: its spec, controller, observer, record and tally."""

    spec: TruckSpec
    ctrl: PolicyTruck
    observer: Any  # sumo_bridge.observe.Observer
    rec: RunRecord  # its own record (rec.t_depart, rec.x_depart: adoption)
    tally: Tally = field(default_factory=Tally)
    x_last: float = math.nan  # front-bumper station at the last step [m]
    ssm: bool = False  # it carries SUMO's SSM device
    obs: Any = None  # its observation at the start of the last step


class Fleet:
    """The automated trucks of one run (see the module docstring).

    Parameters
    ----------
    api
        ``libsumo``.
    setup : RunSetup
    run : RunRecord
        The run's (the ego's) record: fleet events go to its sink, finished trucks' rows to its
        ``fleet`` list; the ego's own events and rows are not touched.
    """

    def __init__(self, api, setup: RunSetup, run: RunRecord):
        self.api, self.setup, self.run = api, setup, run
        sc = setup.sc
        self.share = float(sc.traffic.automated_truck_share)
        self.seed = int(sc.simulation.seed)
        self.trucks: dict[str, FleetTruck] = {}
        self.pending: list[str] = []  # drawn, on the road, waiting for room behind them
        self.seen: set[str] = set()
        self._paths: dict[tuple[int, int], Any] = {}
        self.observers: list[Any] = []  # every observer of the run (a footprint change is told to each)
        self._pairs: set[tuple[str, str]] = set()  # the contacts of the last step
        self.ego = None  # the ego's controller (its claims count for the fleet)
        self.cap: int | None = None  # adopt at most this many (None: all)
        self.adopted = 0  # trucks adopted so far

    @classmethod
    def of(cls, api, setup: RunSetup, run: RunRecord, ego_observer, ego, cap: int | None = None) -> "Fleet | None":
        """The automated trucks of the flow (None at ``traffic.automated_truck_share = 0``: the single-truck run);
        ``ego``: the ego's controller, whose target-lane claims the fleet respects (and it theirs); ``cap``: adopt at
        most this many (a benchmark's option, ``bench_cosim --trucks N``; None: every drawn truck)."""
        if setup.sc.traffic.automated_truck_share <= 0.0:
            return None
        fleet = cls(api, setup, run)
        fleet.cap = cap
        if setup.sc.outputs.ssm:
            # SUMO builds a vehicle's devices from its type when it builds the vehicle: every flow truck built from
            # now on carries the SSM device (measured: the trucks on the road already, or queued, do not)
            api.vehicletype.setParameter(BG_TRUCK_TYPE, "has.ssm.device", "true")
        fleet.ego = ego
        fleet.observers.append(ego_observer)
        fleet.start(api.simulation.getTime())
        return fleet

    def alone_step(self, ego_collisions, run: RunRecord, t: float) -> None:
        """A step after the ego's end: the fleet acts, SUMO steps (the ego's later contacts are not its run's)."""
        self.before_step(t)
        self.api.simulationStep()
        ego_collisions.poll(self.api, run, count_only=True)
        self.after_step(t + self.api.simulation.getDeltaT())

    # ------------------------------------------------------------------ adoption
    def start(self, t: float) -> None:
        """The flow trucks on the road at the run's start that the draw selects: adopted when there is room."""
        self._consider(self.api.vehicle.getIDList(), t)

    def _consider(self, ids, t: float) -> None:
        v = self.api.vehicle
        for vid in ids:
            if vid in self.seen:
                continue
            self.seen.add(vid)
            full = self.cap is not None and self.adopted + len(self.pending) >= self.cap
            if not full and is_automated(vid, v.getTypeID(vid), self.seed, self.share):
                self.pending.append(vid)
        self._adopt_pending(t)

    def _adopt_pending(self, t: float) -> None:
        v, grow = self.api.vehicle, self.setup.geom.length
        still = []
        for vid in self.pending:
            follower, gap = v.getFollower(vid, 50.0) or ("", -1.0)
            room = not follower or gap > grow - v.getLength(vid) + 1.0
            if room:
                self._adopt(vid, t)
            else:
                still.append(vid)
        self.pending = still

    def _adopt(self, vid: str, t: float) -> None:
        """Make ``vid`` an automated truck: its spec, SUMO parameters, controller and observer."""
        from .insertion import road_position

        api, setup = self.api, self.setup
        spec = fleet_spec(api, setup, vid)
        give_footprint(api, setup, spec)
        self.adopted += 1
        rec = RunRecord(vid, sink=self._sink(vid))
        rec.t_depart = t
        x = road_position(api, setup, vid)[0]
        rec.x_depart = x
        rec.paths = self._paths_for(spec.lane, spec.target_lane)
        rec.event("fleet_adopted", t, x=x, lane=spec.lane, payload_t=spec.payload_kg / 1000.0, set_speed=spec.speed_mps)
        ctrl = make_truck(api, setup, rec, rec.paths, spec)
        observer = observer_of(api, setup, spec, lanes=tuple(range(setup.net.lanes)))
        for o in self.observers:
            o.forget(vid)
        self.observers.append(observer)
        self.trucks[vid] = FleetTruck(spec, ctrl, observer, rec, x_last=x, ssm=_has_ssm(api, vid))

    def _sink(self, vid: str):
        sink = self.run.sink

        def fleet_event(kind: str, time: float | None, **data: Any) -> None:
            sink(kind, time, truck=vid, **data)
        return fleet_event

    def _paths_for(self, origin: int, target: int):
        key = (origin, target)
        if key not in self._paths:
            self._paths[key] = path_source(self.setup, origin, target, None)
        return self._paths[key]

    # ------------------------------------------------------------------ the steps
    def before_step(self, t: float) -> None:
        """Adopt the trucks that departed, finish those that leave, and let every controller act."""
        from stplan.traffic import DONE

        self._consider(self.api.simulation.getDepartedIDList(), t)  # and the pending ones that have room now
        road_end = self.setup.road_end - ROAD_END_MARGIN
        held = self._held(t)
        # one after the other from the front of the road back: a claim made counts at once for those behind
        for ft in sorted(self.trucks.values(), key=lambda f: -f.x_last):
            try:
                obs = ft.observer.observe()
            except Exception:  # noqa: BLE001 - it left the simulation (arrived or teleported)
                self._finish(ft, "arrived", t)
                continue
            ctrl = ft.ctrl
            if obs.x > road_end and not ctrl.drive.active:
                self._finish(ft, "road_end", t)
                continue
            vid = ft.spec.vid
            go_on, _ = ctrl.act(t, obs, tuple(c for owner, c in held.items() if owner != vid))
            ft.obs = obs
            mine = ctrl.held_claim(t)
            if mine is None:
                held.pop(vid, None)
            else:
                held[vid] = mine
            if not go_on:  # the roll model ended: rollover, jackknife, loss of path
                self._finish(ft, f"vehicle_{ft.rec.vehicle_status}", t, remove=True)
                continue
            if ctrl.pstate.mode == DONE and not ctrl.drive.active:
                self._next_request(ft, obs.lane)

    def _held(self, t: float) -> dict:
        """Truck id -> the target-lane claim it holds at ``t`` (the ego's included)."""
        ctrls = [ft.ctrl for ft in self.trucks.values()] + ([self.ego] if self.ego is not None else [])
        return {c.owner: c for c in (x.held_claim(t) for x in ctrls) if c is not None}

    def claims(self, t: float, vid: str) -> tuple:
        """The target-lane claims held at ``t`` by every controlled truck but ``vid`` (the ego's included)."""
        return tuple(c for owner, c in self._held(t).items() if owner != vid)

    def _next_request(self, ft: FleetTruck, lane: int) -> None:
        target = fleet_target(lane, self.setup.net.lanes)
        ft.ctrl.retarget(lane, target, self._paths_for(lane, target))

    def after_step(self, t: float) -> None:
        """After SUMO's step ending at ``t``: the fleet's collisions and each truck's tally."""
        self._collisions(t)
        straight = self.setup.frame.straight
        for ft in list(self.trucks.values()):
            now = ft.observer.ego_now()
            if now is None:
                continue
            ft.x_last = now[0]
            drive = ft.ctrl.drive
            cols = drive.columns(ft.ctrl.path, now) if drive.active or not straight else {}
            ft.tally.add(cols, ft.obs.min_ttc if ft.obs is not None else math.nan)

    def _collisions(self, t: float) -> None:
        """New contacts of fleet trucks (a contact that stays is counted once); the truck is finished."""
        cols = self.api.simulation.getCollisions()
        current = set()
        for c in cols:
            pair = (c.collider, c.victim)
            current.add(pair)
            if pair in self._pairs:
                continue
            for vid in pair:
                ft = self.trucks.get(vid)
                if ft is None:
                    continue
                info = describe_collision(c, vid)
                ft.rec.collisions.append({"time": t, **info})
                ft.rec.event("collision", t, **info)
                self._finish(ft, "collision", t)
        self._pairs = current

    def after_close(self, run_dir) -> None:
        """Once SUMO has closed and its SSM log is a table: each finished truck's conflicts."""
        from pathlib import Path

        import pandas as pd

        path = Path(run_dir) / "ssm.parquet"
        add_conflicts(self.run.fleet, pd.read_parquet(path) if path.is_file() else None)

    def finish_all(self, t: float) -> None:
        """The run's end: every truck still controlled is finished."""
        for ft in list(self.trucks.values()):
            self._finish(ft, "end", t)

    def _finish(self, ft: FleetTruck, reason: str, t: float, remove: bool = False) -> None:
        """Hand the truck back to SUMO (or take it off the road), and its row into the run's ``fleet``."""
        vid, ctrl = ft.spec.vid, ft.ctrl
        del self.trucks[vid]
        ft.rec.end_reason, ft.rec.t_end, ft.rec.x_end = reason, t, ft.x_last
        ft.rec.event("fleet_finished", t, reason=reason, x=ft.x_last)
        ctrl.finish()
        if reason not in ("arrived",):
            try:
                ctrl.drive.release()
                if remove:
                    self.api.vehicle.remove(vid)
                else:
                    ctrl.control.cruise(ft.spec.speed_mps)
            except Exception:  # noqa: BLE001 - it has just left the simulation
                pass
        self.run.fleet.append(truck_row(ft, self.setup.sc.planner.name))


def truck_row(ft: FleetTruck, planner: str) -> dict[str, Any]:
    """The ``trucks.parquet`` row of a finished fleet truck (:data:`sumo_bridge.fleet.TRUCK_COLUMNS`)."""
    from stplan.vehicle import make_params

    from .summary import classify_outcome

    rec, spec, tally = ft.rec, ft.spec, ft.tally
    n = {k: len(rec.events_of(k)) for k in ("decision", "lane_change_end", "lane_change_abort", "evasion_end",
                                             "emergency_braking")}
    travel = rec.t_end - rec.t_depart
    dist = rec.x_end - rec.x_depart if math.isfinite(rec.x_end) else math.nan
    status = rec.vehicle_status
    outcome = classify_outcome("ran", "", len(rec.collisions), status, tally.wheel_lift, n["lane_change_end"] > 0,
                               n["lane_change_abort"], evaded=n["evasion_end"] > 0)
    return {
        "truck_id": spec.vid, "role": spec.role, "planner": planner, "payload_t": spec.payload_kg / 1000.0,
        "payload_cg_m": float(make_params(spec.payload_kg).payload_cg_m), "mu": spec.mu,
        "set_speed_kmh": spec.speed_mps * 3.6, "t_enter_s": rec.t_depart, "x_enter_m": rec.x_depart,
        "t_leave_s": rec.t_end, "x_leave_m": rec.x_end, "leave_reason": rec.end_reason,
        "distance_km": dist / 1000.0, "travel_time_s": travel,
        "time_loss_s": travel - dist / spec.speed_mps if math.isfinite(dist) else math.nan,
        "outcome": outcome, "changes_wanted": n["decision"], "changes_made": n["lane_change_end"],
        "changes_abandoned": n["lane_change_abort"], "evasions": n["evasion_end"],
        "ltr_max": 1.0 if status != "ok" else tally.ltr_max, "wheel_lift": tally.wheel_lift,
        "min_ttc_s": tally.min_ttc_s if math.isfinite(tally.min_ttc_s) else math.nan,
        "emergency_brakes": n["emergency_braking"], "collisions": len(rec.collisions),
        "plan_calls": rec.planning.calls, "plan_s": rec.planning.compute_s, "ssm": ft.ssm, "conflicts": math.nan,
    }


def _has_ssm(api, vid: str) -> bool:
    """Whether SUMO built the vehicle with an SSM device (a vehicle without one refuses its device parameters)."""
    try:
        api.vehicle.getParameter(vid, "device.ssm.minTTC")
    except Exception:  # noqa: BLE001 - libsumo: "does not support device parameter ... (no device)"
        return False
    return True


def ego_row(run: RunRecord, summary: dict[str, Any], sc) -> dict[str, Any]:
    """The ego's row of ``trucks.parquet`` (``role = "ego"``), from its summary and record."""
    def num(key: str) -> float:
        v = summary.get(key)
        return float(v) if isinstance(v, (int, float)) else math.nan

    dist = run.x_end - run.x_depart if math.isfinite(run.x_end) else math.nan
    return {
        "truck_id": run.truck_id, "role": "ego", "planner": sc.planner.name, "payload_t": float(sc.ego.payload_t),
        "payload_cg_m": num("payload_cg_m"), "mu": float(sc.ego.mu), "set_speed_kmh": float(sc.ego.speed_kmh),
        "t_enter_s": run.t_depart, "x_enter_m": run.x_depart, "t_leave_s": run.t_end, "x_leave_m": run.x_end,
        "leave_reason": run.end_reason, "distance_km": dist / 1000.0, "travel_time_s": run.t_end - run.t_depart,
        "time_loss_s": num("time_loss_s"), "outcome": str(summary.get("outcome", "")),
        "changes_wanted": len(run.events_of("decision")), "changes_made": len(run.events_of("lane_change_end")),
        "changes_abandoned": len(run.events_of("lane_change_abort")), "evasions": len(run.events_of("evasion_end")),
        "ltr_max": num("ltr_max"), "wheel_lift": bool(summary.get("wheel_lift", False)), "min_ttc_s": num("min_ttc_s"),
        "emergency_brakes": len(run.events_of("emergency_braking")), "collisions": len(run.collisions),
        "plan_calls": run.planning.calls, "plan_s": run.planning.compute_s,
        "ssm": bool(sc.outputs.ssm), "conflicts": math.nan,
    }


def trucks_table(run: RunRecord, summary: dict[str, Any], sc):
    """``trucks.parquet``: the ego's row first (when its run ran), then the finished fleet trucks' rows."""
    import pandas as pd

    rows = ([ego_row(run, summary, sc)] if summary.get("simulation") == "ran" else []) + run.fleet
    return pd.DataFrame(rows, columns=list(TRUCK_COLUMNS))
