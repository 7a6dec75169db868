"""One controlled truck: its roll model, policy state, planning services and actions.

A controller turns the observation of a step into what happens to its truck before SUMO's
next step, and records its events in the run's :class:`~sumo_bridge.record.RunRecord`:

* :class:`PolicyTruck` (the stplan planner, its unconstrained variant and the path baselines)
  asks the pure policy :func:`stplan.traffic.step` (``docs/traffic_policy.md``) and applies
  its action: SUMO's own longitudinal control for ``cruise`` / ``hold``
  (:class:`~sumo_bridge.control.EgoControl`), the roll model for ``manoeuvre`` and ``brake``
  (:class:`~sumo_bridge.drive.ModelDrive`), whose tractor front-bumper pose goes back to SUMO.
  The policy calls back into the planner (:class:`stplan.services.PlanService`), the
  abort check (:class:`stplan.services.AbortPaths`) and the evasion check
  (:class:`stplan.evasion.EvasionPaths`): what they tried comes back in the policy's events.
* :class:`SumoTruck` (the ``sumo`` planner) has no policy: SUMO's own lane-change model moves
  the truck, never to the other side of the origin lane (those lanes are closed to it); the
  controller follows its lateral motion (:mod:`sumo_bridge.sumo_changes`) and, after the
  run, replays SUMO's rear-axle trajectory through the same driver and roll model to obtain
  its LTR.

Both have the same face to the runner loop: ``vid`` (the SUMO id of the truck it controls), ``act``
(before SUMO's step: go on?, the policy's record), ``after_step``, ``under_way``, ``path`` (being
driven, for the rows) and ``finish``. A controller knows its truck only by the id it was made
for, so a run could hold several, each for its own vehicle.
"""
from __future__ import annotations

import math
from typing import Any

from stplan.errors import SimulationError
from stplan.evasion import EvasionPaths
from stplan.services import AbortPaths, PathSource, PlanService
from stplan.traffic import (FULL_BRAKE_DEMAND, Claim, LaneGeometry, PolicyConfig, PolicyContext, PolicyState, StepInput,
                            TruckNow, brake_demand, start_claim)
from stplan.traffic import step as policy_step
from stplan.transitions import change_curvatures, change_stretch, replay_path

from .control import EgoControl
from .drive import ModelDrive
from .insertion import road_position
from .record import PlanStats, RunRecord
from .setup import RunSetup
from .sumo_changes import EGO_LANE_CLASS, SumoChangeTracker, closed_lanes
from .truckspec import TruckSpec

__all__ = ["PolicyTruck", "SumoTruck", "make_truck", "policy_config", "keep_to_the_requested_side"]

#: events after which a truck's target-lane claim is released (its change ended, was cancelled or aborted)
_RELEASES = ("lane_change_end", "lane_change_abort", "lane_change_cancelled", "abort_end")


def policy_config(sc) -> PolicyConfig:
    """The :class:`stplan.traffic.PolicyConfig` of a scenario (its ``planner.start`` and ``[policy]``)."""
    import dataclasses

    p = sc.policy
    base = PolicyConfig()
    return PolicyConfig(
        start=sc.planner.start, clear_margin_s=p.clear_margin_s, service_decel=p.service_decel_mps2,
        enter=dataclasses.replace(base.enter, ttc_s=p.enter_ttc_s, follower_decel=p.enter_follower_decel_mps2,
                                  follower_safe_decel=p.enter_follower_safe_decel_mps2),
        keep=dataclasses.replace(base.keep, ttc_s=p.keep_ttc_s, follower_decel=p.keep_follower_decel_mps2),
        max_attempts=p.max_attempts, top_speed_margin=base.top_speed_margin if p.predict_top_speed else math.inf)


def make_truck(api, setup: RunSetup, rec: RunRecord, paths: PathSource | None, spec: TruckSpec) -> "PolicyTruck | SumoTruck":
    """The controller of the truck ``spec`` (SUMO id ``spec.vid``; its planner's kind), with its SUMO control set up."""
    sc = setup.sc
    control = EgoControl(api, spec.vid, sc.simulation.lateral_mode, sc.simulation.step_s,
                         sumo_driven=paths is None, frame=setup.frame)
    control.setup()
    control.cruise(spec.speed_mps)
    if paths is None:
        return SumoTruck(api, setup, rec, spec)
    return PolicyTruck(setup, rec, paths, control, spec)


class PolicyTruck:
    """A truck driven by the stplan policy (see the module docstring); ``control`` commands the
    SUMO vehicle it drives (its ``ego``: the truck's SUMO id, :attr:`vid`)."""

    def __init__(self, setup: RunSetup, rec: RunRecord, paths: PathSource, control: EgoControl, spec: TruckSpec):
        from stplan.boundary import LTR_THRESHOLD, TRACKING_LIMIT_M
        from stplan.decision import decide

        sc, net = setup.sc, setup.net
        self.setup, self.rec, self.control, self.spec = setup, rec, control, spec
        self.vid = control.ego  # the SUMO id of the truck
        cfg = policy_config(sc)
        self.drive = ModelDrive(setup, spec.truck_model(), spec)
        road = None if setup.frame.straight else net.reference
        self.plans = PlanService(paths, spec.mu, spec.payload_kg, cfg.plan_speed_step, self.drive.truck.driver)
        self.aborts = AbortPaths(self.drive.truck, LTR_THRESHOLD, TRACKING_LIMIT_M, road=road)
        self.evasions = EvasionPaths(LTR_THRESHOLD, TRACKING_LIMIT_M, sc.simulation.step_s, road=road)
        rec.event("policy", rec.t_depart, **cfg.to_json())
        self.ctx = PolicyContext(cfg, self._lane_geometry(spec.lane, spec.target_lane), spec.mu, spec.speed_mps,
                                 sc.simulation.step_s, decide, self.plans, self.aborts, origin=spec.lane,
                                 target=spec.target_lane, max_decel=spec.brake_capacity, evade=self._evade)
        self.pstate = PolicyState()
        self.t_done = math.nan  # SUMO time the last manoeuvre ended (its after_change_s runs from there)
        self._plan_totals = PlanStats()  # the planning of the requests before the current one (retarget)
        self.claim: Claim | None = None  # its claim on the target lane of the change it started (reservation)

    def _lane_geometry(self, origin: int, target: int) -> LaneGeometry:
        """The policy's lane geometry of a change from ``origin`` to ``target``."""
        net, geom = self.setup.net, self.setup.geom
        return LaneGeometry(net.lane_centres_y[origin], net.lane_centres_y[target], net.lane_widths[origin], geom.width,
                            geom.length, geom.front_to_rear_axle)

    def retarget(self, origin: int, target: int, paths: PathSource) -> None:
        """A fleet truck's next request: a change from ``origin`` to ``target`` planned from ``paths``.

        The policy starts afresh (a new :class:`~stplan.traffic.PolicyState`), with the
        braking it remembers carried over; the planning counts of the earlier requests are kept.
        """
        import dataclasses

        self._plan_totals = self._plan_stats()
        self.plans = PlanService(paths, self.spec.mu, self.spec.payload_kg, self.ctx.cfg.plan_speed_step,
                                 self.drive.truck.driver)
        self.ctx = dataclasses.replace(self.ctx, geom=self._lane_geometry(origin, target), plan=self.plans,
                                       origin=origin, target=target)
        old = self.pstate
        self.pstate = PolicyState(brake_cmd=old.brake_cmd, brake_hist=old.brake_hist)
        self.t_done = math.nan

    @property
    def path(self):
        """The manoeuvre path being driven (None: none)."""
        man = self.pstate.man
        return man.path if man is not None else None

    def under_way(self) -> bool:
        """A lane change or abort is being driven, or its after_change_s after the end is running."""
        return math.isfinite(self.t_done) or self.drive.active

    def _evade(self, now: TruckNow, lane: int, decel: float):
        """The policy's evasion service: roll-checked evasive paths from the truck's state into ``lane``.

        A copy of the roll model in the truck's state (set at rest where SUMO has the truck when
        the model is not driving, its brakes applied at SUMO's braking of the step, ``now.braking``,
        as the truck's own model will start) drives each candidate with the brake demand ``decel`` held.
        """
        twin = self.drive.truck.copy()
        if not self.drive.active:
            self.drive.reset(now.x_rear, now.y_rear, max(now.speed, 1.0), model=twin, brake_decel=now.braking)
        return self.evasions(twin, float(self.setup.net.lane_centres_y[lane]), float(decel))

    def _curvature_ahead(self, now: TruckNow) -> tuple[float, ...]:
        """The road's curvature range over the stretch a change started now would cover.

        From the path's start (the run-in ahead of the rear axle) over the longest candidate
        plus the settling after it, of the origin lane's centre line; a curvature that changes
        there (a clothoid) is judged at both ends of its range.
        """
        from stplan.vehicle import lead_in

        sc = self.setup.sc
        v = max(now.speed, 1.0)
        lo, hi = change_stretch(now.x_rear + lead_in(v, self.drive.truck.driver), v, sc.simulation.after_change_s)
        return change_curvatures(self.setup.frame.curvature_range(lo, hi), self.setup.net.lane_centres_y[self.ctx.origin])

    def act(self, t: float, obs, claims: tuple[Claim, ...] = ()) -> tuple[bool, dict[str, Any]]:
        """The policy's step and its action applied; (go on?, the policy's record of the step).

        ``claims``: the target-lane claims other controlled trucks hold (stplan.traffic.reservation).
        """
        now = self.drive.truck_now(obs)
        kappa = (0.0,) if self.setup.frame.straight else self._curvature_ahead(now)
        res = policy_step(self.pstate, StepInput(t, obs, now, kappa, claims), self.ctx)
        self.pstate = res.state
        for kind, data in res.events:
            self.rec.event(kind, t, **data)
            if kind in ("lane_change_end", "evasion_end"):
                self.t_done = t
            if kind in _RELEASES:
                self.claim = None
        man = res.action.start
        if man is not None and man.kind == "lane_change":
            self.claim = start_claim(self.vid, self.ctx.target, t, now.x_rear, now.x_front, man.x_end, man.speed,
                                     self.setup.geom.length, self.ctx.cfg.after_change_s)
        return self._apply(res.action, obs, t), res.record

    def held_claim(self, t: float) -> Claim | None:
        """Its claim on a target lane at time ``t`` (None: none, or it has run out)."""
        c = self.claim
        return c if c is not None and c.t1 >= t else None

    def _apply(self, action, obs, t: float) -> bool:
        """Apply the policy's action for the next step; False when the roll model ended the run.

        SUMO moves the truck for ``cruise`` / ``hold``, the roll model for ``manoeuvre`` and
        ``brake`` (an in-lane brake is driven on a lane-keeping path); an unknown kind is an error.
        """
        if action.start is not None:
            curvature = self.drive.begin(action.start, obs, braking=action.braking.decel > 0.0)
            if not math.isnan(curvature):
                self.rec.path_world_curvature = curvature
        if action.longitudinal == "cruise":
            self.drive.release()
            self.control.cruise(action.speed)
            return True
        if action.longitudinal == "hold":
            self.drive.release()
            self.control.hold(action.speed)
            return True
        if action.longitudinal == "brake" and not self.drive.active:
            self.drive.begin_braking(obs)
        elif action.longitudinal not in ("brake", "manoeuvre"):  # a new kind must be applied, not driven as a cruise
            raise SimulationError(f"the runner cannot apply the policy's longitudinal action {action.longitudinal!r}")
        return self._drive_model(action, obs, t)

    def _drive_model(self, action, obs, t: float) -> bool:
        """The roll model drives the truck for one step; its pose goes to SUMO."""
        dt = self.setup.sc.simulation.step_s
        decel = brake_demand(action.braking.decel, self.ctx.capacity)  # at the capacity: full braking (ABS)
        st = self.drive.advance(dt, action.speed, decel, brake=action.longitudinal == "brake")
        if st.status != "ok":
            # rollover / jackknife / loss of path: a result of the run, not a failure of it
            self.rec.event("vehicle_model_terminal", t + dt, status=st.status, x=st.x, y=st.y)
            self.rec.vehicle_status = st.status
            self.rec.end_reason = f"vehicle_{st.status}"
            return False
        if self.setup.frame.straight:
            self.control.put_pose(obs.x, obs.y, st.front_x, st.front_y, st.heading)
        else:
            s_f, d_f = self.drive.front_road(st)
            self.control.put_pose(obs.x, obs.y, s_f, d_f, st.heading, lane=obs.lane, world=(st.front_x, st.front_y))
        man = self.pstate.man
        if self.drive.check_settled(man):
            self.rec.event("settled", t + dt, manoeuvre=man.kind, after_s=t + dt - man.t_start)
        return True

    def after_step(self, t: float) -> None:
        """Nothing to follow after SUMO's step: the policy drove the truck."""

    def _plan_stats(self) -> PlanStats:
        """What the planning services did, with the earlier requests' (:meth:`retarget`)."""
        before = self._plan_totals
        check = self.plans.source.check_stats() or {}
        return PlanStats(before.calls + self.plans.calls, before.compute_s + self.plans.compute_s, check or before.check)

    def finish(self) -> None:
        """What the planning services did, into the record."""
        self.rec.planning = self._plan_stats()


def keep_to_the_requested_side(api, setup: RunSetup, spec: TruckSpec) -> tuple[int, ...]:
    """Close the lanes on the other side of the origin lane to the truck ``vid`` alone; the lanes closed.

    The truck's vehicle becomes :data:`~sumo_bridge.sumo_changes.EGO_LANE_CLASS` (``setVehicleClass``
    changes only the class: its type's parameters, speed limits and lane-change parameters stay
    as the route file set them, no vClass default is applied again) and the other lanes of the
    road's edge there disallow that class besides what they disallowed before (no other vehicle
    has it). SUMO's lane-change model then never takes the truck there, whatever its motive
    (:func:`~sumo_bridge.sumo_changes.closed_lanes`, docs/sumo_notes.md#the-sumo-planner).
    """
    vid = spec.vid
    lanes = closed_lanes(setup.net.lanes, spec.lane, spec.target_lane)
    if not lanes:  # a left change from lane 0, a right one from the leftmost lane: nothing to close
        return lanes
    api.vehicle.setVehicleClass(vid, EGO_LANE_CLASS)
    for i in lanes:
        lane = f"{setup.net.edge_id}_{i}"
        api.lane.setDisallowed(lane, [*api.lane.getDisallowed(lane), EGO_LANE_CLASS])
    return lanes


#: SUMO braking beyond which the replay asks the roll model's brakes directly (the speed controller asks
#: at most the service deceleration, stplan.vehicle.params.BrakeConfig.service_decel) [m/s^2]
REPLAY_BRAKE_MPS2 = 3.0
REPLAY_SPEED_GAIN = 2.0  # brake demand per m/s the model runs faster than SUMO's truck while braking [1/s]


def replay_longitudinal(st, v, i: int, dt: float) -> dict:
    """The roll model's longitudinal input for step ``i`` of a replay of SUMO's speeds ``v``.

    SUMO's own lane change drives a kinematic truck that brakes up to the capacity at once; the
    speed controller the replay drives with asks the brakes for at most service braking, so
    behind an obstacle the replayed truck ran faster than SUMO's, along SUMO's path, and the
    roll model rolled it over where SUMO's truck was crawling. Where SUMO brakes harder than
    :data:`REPLAY_BRAKE_MPS2` (now or one brake lag ahead), or the model has fallen more than
    0.5 m/s behind in braking, the brakes are asked for SUMO's deceleration one brake lag ahead
    plus a correction of the speed difference; elsewhere the model tracks SUMO's speed.
    """
    from stplan.vehicle.braking import BRAKE_LAG_S

    target = max(float(v[i]), 1.0)
    n = len(v)

    def sumo_decel(k: int) -> float:
        k = min(max(k, 1), n - 1)
        return (float(v[k - 1]) - float(v[k])) / dt

    # the replay knows SUMO's whole trajectory: the brakes are asked for SUMO's deceleration one
    # air-brake lag ahead, so that the model's lagged brakes act when SUMO's truck brakes
    lead = int(round(BRAKE_LAG_S / dt))
    decel = max(sumo_decel(i), sumo_decel(i + lead)) if i > 0 else 0.0
    # the model's speed against SUMO's at the same instant (the start of the step)
    ahead = (st.speed - float(v[i - 1])) if st is not None and i > 0 else 0.0
    if decel > REPLAY_BRAKE_MPS2 or ahead > 0.5:
        return {"decel": min(max(sumo_decel(i + lead) + REPLAY_SPEED_GAIN * ahead, 0.0), FULL_BRAKE_DEMAND)}
    return {"speed": target}


class SumoTruck:
    """A truck driven by SUMO's own lane-change model (the ``sumo`` planner; see the module docstring)."""

    def __init__(self, api, setup: RunSetup, rec: RunRecord, spec: TruckSpec):
        vid = spec.vid
        self.api, self.setup, self.rec, self.vid, self.spec = api, setup, rec, vid, spec  # vid: the SUMO id of the truck
        self.closed = keep_to_the_requested_side(api, setup, spec)  # to the requested side only
        rec.event("sumo_lanes_closed", rec.t_depart, lanes=list(self.closed), vclass=api.vehicle.getVehicleClass(vid))
        self.drive = ModelDrive(setup, None, spec)  # the roll model rests during the run and replays SUMO's path after it
        self.changes = SumoChangeTracker(setup.net.lane_centres_y, spec.lane, spec.target_lane)
        self.trajectory: list[tuple[float, float, float, float, float]] = []  # t, x, y, angle [deg], speed
        self.started = False
        self.t_done = math.nan
        self.path = None

    def under_way(self) -> bool:
        """SUMO's lane change has started and its after_change_s has not run out."""
        return math.isfinite(self.t_done) or self.started

    def act(self, t: float, obs, claims: tuple[Claim, ...] = ()) -> tuple[bool, dict[str, Any]]:
        return True, {"policy_mode": "sumo"}

    def held_claim(self, t: float) -> None:
        """SUMO's lane change claims nothing."""
        return None

    def after_step(self, t: float) -> None:
        """Follow SUMO's lateral motion of the step that ended at ``t``: its lane changes."""
        ex, ey = road_position(self.api, self.setup, self.vid)
        self.trajectory.append((t, ex, ey, self._angle(ex, ey), self.api.vehicle.getSpeed(self.vid)))
        self._detect_change(t, ex, ey)

    def _angle(self, s_front: float, d_front: float) -> float:
        """SUMO's angle of the truck [deg], relative to the road on a curve.

        SUMO's angle is the direction from the rear bumper to the front bumper; on a curve it is
        taken relative to the road's heading at the middle of that chord (docs/sumo_notes.md#curved-roads).
        """
        ang = self.api.vehicle.getAngle(self.vid)
        if self.setup.frame.straight:
            return ang
        road = self.setup.frame.to_world(s_front - 0.5 * self.setup.geom.length, d_front)[2]
        return (ang + math.degrees(road)) % 360.0

    def _detect_change(self, t: float, x: float, y: float) -> None:
        """The ``sumo`` planner's lane changes from SUMO's lateral motion (sumo_bridge/sumo_changes.py)."""
        step = self.changes.update(t, x, y)
        spec, rec, d_fr = self.spec, self.rec, self.setup.geom.front_to_rear_axle
        if step.lc_mode is not None:  # SUMO's own until the requested change is made, then none (only one)
            self.api.vehicle.setLaneChangeMode(self.vid, step.lc_mode)
        if step.start:
            self.started = True
            lead = rec.rows[-1].get("origin_leader_gap", math.nan) if rec.rows else math.nan
            rec.event("lane_change_start", t, x=x, rear_x=x - d_fr, y=y, by="sumo", speed=self.trajectory[-1][4],
                      gap_leader=lead, lane=spec.lane, target_lane=spec.target_lane)
        if step.finished is not None:
            rec.event("sumo_lane_change", t, by="sumo", **step.finished.as_event())
        if step.abort:
            rec.event("lane_change_abort", t, x=x, y=y, by="sumo", reason="SUMO moved back (or past the target lane)")
        if step.end:
            f = step.finished
            rec.event("lane_change_end", t, x=x - d_fr, front_x=x, y=y, by="sumo", duration=f.t_end - f.t_start,
                      distance=f.x_end - f.x_start)
            self.t_done = t

    def finish(self) -> None:
        """Track SUMO's own lane change with the driver + roll model: the rows get its values."""
        if len(self.trajectory) < 8 or self.rec.invalid:
            return
        import numpy as np

        sc, rec, drive = self.setup.sc, self.rec, self.drive
        d_fr = self.setup.geom.front_to_rear_axle
        t, xf, yf, ang, v = np.array(self.trajectory).T
        heading = np.radians(90.0 - ang)
        xr = xf - d_fr * np.cos(heading)
        yr = yf - d_fr * np.sin(heading)
        # run-in: straight line before the first sample so the preview has something to see
        pre_x = np.linspace(xr[0] - 60.0, xr[0] - 0.5, 30)
        path = replay_path(np.concatenate([pre_x, xr]), np.concatenate([np.full(30, yr[0]), yr]))
        drive.truck = self.spec.truck_model()
        drive.reset(float(xr[0]), float(yr[0]), max(float(v[0]), 1.0))
        drive.truck.set_path(path, road=drive.road)
        rec.replay_path = path
        drive.active = True
        dt = sc.simulation.step_s
        for i, row in enumerate(rec.rows[:len(t)]):
            drive.st = st = drive.truck.advance(dt, **replay_longitudinal(drive.st, v, i, dt))
            if st.status != "ok":
                rec.vehicle_status = st.status
                break
            row.update(drive.columns(None, (math.nan, math.nan, math.nan)))
            row.update(ref_y=float(path.y_at(drive.station(st))), sumo_x=xf[i], sumo_y=yf[i], sumo_angle=ang[i])
        drive.release()
