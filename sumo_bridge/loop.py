"""The co-simulation runner: SUMO traffic, the truck's policy and the embedded roll model.

The runner is thin on purpose. Every SUMO step (default 0.05 s) it

1. **observes** the per-lane leaders and followers of the origin and target lanes and the
   time to collision with any vehicle the truck's footprint overlaps laterally
   (:mod:`sumo_bridge.observe`);
2. asks the **policy** (:func:`stplan.traffic.step`, a pure state machine without SUMO;
   ``docs/traffic_policy.md``) what to do: cruise (SUMO drives at the set speed), hold the
   speed exactly (approaching a slower leader), or drive a manoeuvre path. The policy calls
   back into the planner (:class:`stplan.services.PlanService`: the path cluster and
   the roll-stability boundary) and, for an abort, into :class:`stplan.services.AbortPaths`
   (an abort path is simulated by the roll model from the truck's current state first);
3. **applies** it: SUMO's own longitudinal control, or the roll model
   (:meth:`stplan.vehicle.TruckModel.advance`, 5 ms substeps) whose tractor front-bumper
   pose goes back into SUMO (:mod:`sumo_bridge.control`: ``setSpeed`` + ``changeSublane`` in
   sublane mode, ``moveToXY`` in fast mode);
4. **records** one row per step and every event, polling collisions every step (a collision
   is logged the moment SUMO reports it, before anything that may fail after it).

The ``sumo`` planner has no policy: SUMO's own lane-change model (LC2013, or SL2015 in
sublane mode; ``--lanechange.duration`` in fast mode so that the change is continuous)
moves the truck, and its LTR is obtained afterwards by replaying the rear-axle trajectory
SUMO produced through the same driver and roll model (:meth:`_Run._replay`).

While the truck drives straight with a settled model the roll model is not integrated:
straight running is an exact equilibrium of the model (zero slip, roll, articulation), so
the recorded values are the equilibrium values and the co-simulation costs almost nothing
beyond SUMO outside the manoeuvre.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time as _time
import traceback
import warnings
from pathlib import Path
from typing import Any

from stplan.errors import EnvironmentFault, InputError, SimulationError, StplanError
from stplan.evasion import EvasionPaths
from stplan.outdir import describe_os_error, is_environment_error
from stplan.road import lane_curvature
from stplan.services import AbortPaths, PathSource, PlanService
from stplan.traffic import (AccelTrend, LaneGeometry, PolicyConfig, PolicyContext, PolicyState, StepInput, TruckNow,
                            step as policy_step)
from stplan.transitions import change_curvatures, change_stretch, replay_path, with_straight_tail
from stplan.units import rad_to_deg

from .control import EgoControl
from .cornering import Cornering
from .demand import EGO_ID, EGO_TYPE, ROUTE_ID, EgoGeometry, scripted_type_id, truck_brake_capacity, write_routes
from .network import Network, place_network
from .observe import Observer
from .outputs import sumo_output_args, write_sumo_outputs
from .roadframe import RoadFrame
from .runfolder import RunFolder
from .scenario import Scenario, dump_toml, scenario_to_dict
from .session import GUI_VIEW, GuiOptions, SumoSession, first_error_line
from .sumocfg import SUMOCFG, write_sumocfg
from .summary import TIMESERIES_COLUMNS, failed_summary, summarise, versions
from .traffic_state import RunInputs, adopt_state, ensure_state, traffic_args, warmup_steps

__all__ = ["run_scenario", "ego_geometry", "policy_config", "TIMESERIES_COLUMNS", "RunWarning"]

INSERT_TIMEOUT = 5.0  # simulated seconds to get the ego and scripted vehicles on the road [s]
ROAD_END_MARGIN = 50.0  # stop when the ego's front is this close to the end of the road [m]
STOPPED_S = 5.0  # a truck standing this long ends the run [s]
#: a lane change (or abort) under way when the scenario's duration is reached is driven to its
#: end and its after_change_s, for at most this much longer [s]
MAX_OVERRUN_S = 30.0
END_LATERAL_TOL = 0.10  # settled after the manoeuvre: rear axle within this of the goal centre line [m]
END_YAW_TOL = math.radians(0.3)  # ... and |yaw rate| below this [rad/s]
SETTLED = dict(ltr=2e-3, yaw=math.radians(0.02), steer=math.radians(0.01), y=0.01)  # model settled
# ... on a curve, against steady cornering: the curvature of a clothoid changes faster than the model's
# roll and yaw modes follow exactly (0.01-0.02 of LTR behind quasi-steady at 100 km/h on the shipped ones)
SETTLED_CURVE = dict(ltr=0.02, yaw=math.radians(0.2), steer=math.radians(0.1), y=0.02)
GUI_ZOOM = 500.0  # sumo-gui zoom that shows about 500 m of road around the truck [%]
POSITION_TOL = 1.0  # inserted vehicles within this of where the scenario puts them [m]
SPEED_TOL = 1.0  # ... and of their speed [m/s]
CORNERING_MIN_SPEED = 3.0  # slowest speed whose steady cornering the rows take on a curve [m/s]


INSERT_MIN_GAP_M = 2.5  # the gap left at the stop behind the leader: the truck's minGap [m]


def insertion_gap_needed(speed: float, decel: float, leader_speed: float, leader_decel: float) -> float:
    """Bumper gap a vehicle inserted at ``speed`` needs behind a leader to stop at ``decel`` [m].

    Braking at ``decel`` from the moment of its insertion (an automated truck: no reaction
    time) behind a leader that brakes to a stop at ``leader_decel``, and the minGap left at
    the stop: ``v^2 / (2 b) - v_l^2 / (2 b_l) + 2.5 m`` (at least the 2.5 m). The truck at
    100 km/h and 3 m/s^2 needs 131 m behind a stopped car, 124 m behind a queue at 8 m/s.
    """
    need = speed * speed / (2.0 * decel) - leader_speed * leader_speed / (2.0 * leader_decel)
    return max(need, 0.0) + INSERT_MIN_GAP_M


def lead_in(speed: float, driver) -> float:
    """The roll boundary's run-in ahead of the rear axle (stplan.vehicle.lead_in)."""
    return _vehicle("lead_in")(speed, driver)


def _vehicle(name: str):
    import stplan.vehicle as v

    return getattr(v, name)


def ego_geometry(payload_kg: float) -> EgoGeometry:
    """SUMO footprint of the ego from the vehicle parameters (overall length, width)."""
    p = _vehicle("make_params")(payload_kg)
    length = p.x_front + p.c + p.trailer_rear
    return EgoGeometry(length=float(length), width=float(max(p.tractor_width, p.trailer_width)),
                       front_to_rear_axle=float(p.x_front - p.x_rear))


def policy_config(sc: Scenario) -> PolicyConfig:
    """The :class:`stplan.traffic.PolicyConfig` of a scenario (its ``planner.start`` and ``[policy]``)."""
    p = sc.policy
    base = PolicyConfig()
    return PolicyConfig(
        start=sc.planner.start, clear_margin_s=p.clear_margin_s, service_decel=p.service_decel_mps2,
        enter=dataclasses.replace(base.enter, ttc_s=p.enter_ttc_s, follower_decel=p.enter_follower_decel_mps2,
                                  follower_safe_decel=p.enter_follower_safe_decel_mps2),
        keep=dataclasses.replace(base.keep, ttc_s=p.keep_ttc_s, follower_decel=p.keep_follower_decel_mps2),
        max_attempts=p.max_attempts, top_speed_margin=base.top_speed_margin if p.predict_top_speed else math.inf)


class _Run:
    def __init__(self, sc: Scenario, folder: RunFolder, progress: bool, gui: bool | GuiOptions,
                 inputs: RunInputs | None = None):
        self.sc = sc
        self.folder = folder
        self.progress = progress
        self.gui = gui
        self.inputs = inputs or RunInputs()
        self.state = None  # the saved warm-up the run starts from (None: SUMO begins at 0)
        self.extra: dict[str, Any] = {}  # summary keys of the run's inputs (merged by summarise)
        self.rows: list[dict[str, Any]] = []
        self.events: list[dict[str, Any]] = []  # the run's events (also in events.jsonl)
        self.collisions: list[dict[str, Any]] = []
        self.other_collisions = 0
        self._col_pairs: set = set()
        self.t_depart = math.nan
        self.x_depart = math.nan
        self.t_end = math.nan
        self.x_end = math.nan
        self.end_reason = ""
        self.invalid = ""
        self.vehicle_status = "ok"
        self.wall: dict[str, float] = {}
        self.paths: PathSource | None = None
        self.sumo_lat: list[tuple[float, float, float, float, float]] = []  # sumo planner: t, x, y, angle, speed

    # ------------------------------------------------------------------ events
    def event(self, kind: str, t: float | None, **data: Any) -> None:
        self.folder.event(kind, t, **data)
        self.events.append({"event": kind, "time": t, **data})

    # ------------------------------------------------------------------ set-up
    def _start_args(self) -> list[str]:
        """Where SUMO starts: the saved warm-up state, or time 0."""
        return ["--load-state", str(self.state.file)] if self.state is not None else ["--begin", "0"]

    def _sumo_args(self, net: Network, routes: Path) -> list[str]:
        args = ["-n", str(net.net_file), "-r", str(routes), *traffic_args(self.sc), *self._start_args()]
        return args + sumo_output_args(self.sc, self.folder.dir, EGO_ID)

    def _place_inputs(self) -> Network:
        """The net and the saved warm-up state, inside the results tree (sumo_bridge/traffic_state.py)."""
        sc, inp = self.sc, self.inputs
        root = Path(inp.shared_dir) if inp.shared_dir is not None else self.folder.dir
        net = place_network(sc.road, root, inp.net_file)
        if inp.state_file is not None and warmup_steps(sc):
            self.state = adopt_state(sc, net, Path(inp.state_file).parent, root)
        else:
            self.state = ensure_state(sc, net, root)
        self.wall["warmup_s"] = self.state.build_s if self.state is not None else 0.0
        self.extra = _input_keys(self.folder.dir, net, self.state)
        if self.state is not None:
            self.event("traffic_state", self.state.time_s, file=self.extra["state_file"], key=self.state.key,
                       made=self.state.made, build_s=self.state.build_s)
        return net

    def _write_sumocfg(self, net: Network, routes: Path) -> None:
        write_sumocfg(self.folder.dir / SUMOCFG, net.net_file, routes, self.state.file if self.state else None,
                      traffic_args(self.sc) + ([] if self.state else ["--begin", "0"]),
                      comment=f"{self.sc.name}: the road and the traffic of this run. The truck is driven by stplan "
                              "over TraCI: 'stplan replay' of this folder with its gui option shows it.")

    def _show_in_gui(self) -> None:
        """sumo-gui: follow the truck; the screenshot asked for (written by the next step)."""
        opts = self.gui if isinstance(self.gui, GuiOptions) else GuiOptions()
        if not self.gui or self.invalid:
            return
        if opts.track_truck:
            s, d = self._road_position(EGO_ID)
            x, y, _ = self.frame.to_world(s + 150.0, d)
            self.api.gui.setZoom(GUI_VIEW, GUI_ZOOM)
            self.api.gui.setOffset(GUI_VIEW, x, y)  # the truck and the road ahead of it
            self.api.gui.trackVehicle(GUI_VIEW, EGO_ID)
        if opts.screenshot is not None:
            self.api.gui.screenshot(GUI_VIEW, str(Path(opts.screenshot).absolute()))

    def execute(self) -> dict[str, Any]:
        sc = self.sc
        t0 = _time.perf_counter()
        self.net = net = self._place_inputs()
        self.frame = RoadFrame(net)
        self.geom = ego_geometry(sc.ego.payload_kg)
        # the roll model's state at rest while SUMO drives on a curve (steady cornering)
        self.cornering = None if self.frame.straight else Cornering(sc.ego.payload_kg, sc.ego.mu, sc.ego.payload_cg_m or None)
        # with a saved state the background demand comes from the state: the run adds the truck's type
        routes = write_routes(self.folder.dir / "routes.rou.xml", sc, net, self.geom, background=self.state is None)
        bridge = sc.planner.name != "sumo"
        if bridge:
            offset = net.lane_centres_y[sc.target_lane] - net.lane_centres_y[sc.ego.lane]
            self.paths = PathSource(sc.planner, offset, sc.ego.payload_cg_m or None, curved=not self.frame.straight,
                                    origin_offset=net.lane_centres_y[sc.ego.lane])
        self._write_sumocfg(net, routes)
        self.wall["setup_s"] = _time.perf_counter() - t0 - self.wall["warmup_s"]
        self.log = self.folder.dir / "sumo.log"
        with SumoSession(self._sumo_args(net, routes), gui=self.gui, log=self.log) as api:
            self.api = api
            t1 = _time.perf_counter()
            self._warmup()
            self.wall["warmup_s"] += _time.perf_counter() - t1
            self._insert()
            self._show_in_gui()
            t2 = _time.perf_counter()
            if not self.invalid:
                self._loop(bridge)
            self.wall["loop_s"] = _time.perf_counter() - t2
        write_sumo_outputs(sc, self.folder.dir)
        if not bridge and not self.invalid:
            self._replay()
        return summarise(self)

    def _warmup(self) -> None:
        if self.state is not None:
            return  # simulated once (sumo_bridge/traffic_state.py) and loaded: SUMO is at its end
        for _ in range(warmup_steps(self.sc)):
            self.api.simulationStep()
        self._poll_collisions(count_only=True)

    def _clear_zone(self, lane: int, front: float, length: float, speed: float = 0.0, decel: float = 4.5) -> list[str]:
        """Remove background vehicles where a scripted vehicle or the ego is inserted.

        Around the inserted vehicle (a safe following distance behind it, a little ahead), and
        further ahead every vehicle it could not stop behind at ``decel`` when inserted at
        ``speed`` (:func:`insertion_gap_needed` with that vehicle's speed and deceleration).
        """
        api, net = self.api, self.net
        lo_y, hi_y = net.lane_bounds(lane)
        removed = []
        for vid in api.vehicle.getIDList():
            if not vid.startswith("bg"):
                continue
            x, y = self._road_position(vid)
            vlen = api.vehicle.getLength(vid)
            w = api.vehicle.getWidth(vid)
            if y + w / 2 <= lo_y or y - w / 2 >= hi_y:
                continue
            # keep a margin of a safe following distance behind and a little ahead
            near = x > front - length - 60.0 and x - vlen < front + 40.0
            ahead = x - vlen >= front and x - vlen - front < insertion_gap_needed(
                speed, decel, api.vehicle.getSpeed(vid), api.vehicle.getDecel(vid))
            if near or ahead:
                api.vehicle.remove(vid)
                removed.append(vid)
        return removed

    def _too_close(self) -> str:
        """Why the truck cannot be inserted where the scenario puts it ("" if it can): a scripted
        vehicle ahead in its lane that it cannot stop behind at service braking (not a hazard)."""
        sc = self.sc
        v, b = sc.ego.speed_mps, self.service_decel
        for veh in sc.vehicles:
            gap = veh.offset_m - veh.length
            if veh.lane != sc.ego.lane or veh.offset_m <= 0.0 or veh.hazard:
                continue
            need = insertion_gap_needed(v, b, veh.speed_mps, veh.decel)
            if gap < need:
                return (f"the truck at {v:.1f} m/s cannot stop at {b:.1f} m/s^2 behind {veh.id} {gap:.0f} m ahead "
                        f"(needs {need:.0f} m; mark it hazard = true to test an emergency)")
        return ""

    def _road_position(self, vid: str) -> tuple[float, float]:
        """Station and offset of a vehicle's front-bumper centre (world x, y on the straight road)."""
        v = self.api.vehicle
        if self.frame.straight:
            return v.getPosition(vid)
        return self.frame.of_lane(v.getLaneIndex(vid), v.getLanePosition(vid), v.getLateralLanePosition(vid))

    def _lane_pos(self, lane: int, station: float) -> float:
        """SUMO lane position on ``lane`` of the cross-section at ``station``: the scenario's positions are
        stations along the road, so that vehicles it puts side by side are side by side on a curve too."""
        return self.frame.lane_position(lane, station)

    def _add(self, vid: str, typ: str, lane: int, front: float, speed: float) -> str:
        """Insert a vehicle exactly there, now (moveTo forces the insertion; docs/sumo_notes.md#step-ordering).

        Returns why SUMO refused it ("" if it did not): a scenario SUMO cannot realise is an
        invalid scenario, not a failure of the software.
        """
        api = self.api
        try:
            api.vehicle.add(vid, ROUTE_ID, typeID=typ, depart="now", departLane=str(lane), departPos=f"{front:.3f}",
                            departSpeed=f"{speed:.4f}")
            api.vehicle.moveTo(vid, f"{self.net.edge_id}_{lane}", float(front))
            api.vehicle.setSpeed(vid, float(speed))
        except Exception as exc:  # noqa: BLE001 - libsumo.TraCIException: SUMO's own one-line reason
            return f"SUMO refused {vid}: {' '.join(str(exc).split())}"
        return ""

    def _insert(self) -> None:
        api, sc = self.api, self.sc
        t = api.simulation.getTime()
        # the scenario's placement is judged at the service braking, whatever the road gives (a truck on ice
        # that cannot brake at it is an emergency of the run, not a mistake of the scenario)
        self.service_decel = sc.policy.service_decel_mps2
        close = self._too_close()
        if close:
            self._invalid(close, t)
            return
        removed = self._clear_zone(sc.ego.lane, sc.ego.depart_pos_m, self.geom.length, sc.ego.speed_mps, self.service_decel)
        refused = [self._add(EGO_ID, EGO_TYPE, sc.ego.lane, self._lane_pos(sc.ego.lane, sc.ego.depart_pos_m), sc.ego.speed_mps)]
        for v in sc.vehicles:
            front = sc.ego.depart_pos_m + v.offset_m
            removed += self._clear_zone(v.lane, front, v.length, v.speed_mps, v.decel)
            front = self._lane_pos(v.lane, front)
            typ = scripted_type_id(v.type)
            if v.length_m or v.decel_mps2:
                typ_own = f"{typ}_{v.id}"
                api.vehicletype.copy(typ, typ_own)
                if v.length_m:
                    api.vehicletype.setLength(typ_own, float(v.length_m))
                if v.decel_mps2:
                    api.vehicletype.setDecel(typ_own, float(v.decel_mps2))
                    api.vehicletype.setEmergencyDecel(typ_own, max(float(v.decel_mps2), api.vehicletype.getEmergencyDecel(typ_own)))
                typ = typ_own
            refused.append(self._add(v.id, typ, v.lane, front, v.speed_mps))
        if removed:
            self.event("insertion_zone_cleared", t, removed=removed)
        api.simulationStep()
        wanted = {EGO_ID, *(v.id for v in sc.vehicles)}
        overlap = [f"{c.collider} and {c.victim}" for c in api.simulation.getCollisions() if {c.collider, c.victim} & wanted]
        self._poll_collisions(count_only=True)  # contacts made by the insertion itself are the scenario's, not the truck's
        refused = [r for r in refused if r]
        self.t_depart = api.simulation.getTime()
        self.invalid = (refused[0] if refused else f"{overlap[0]} overlap at the insertion" if overlap
                        else self._check_insertion())
        if self.invalid:
            self._invalid(self.invalid, self.t_depart)
            return
        self._start_ego()

    def _invalid(self, reason: str, t: float) -> None:
        """The scenario cannot be realised as written: the run ends before the truck drives."""
        self.invalid = reason
        self.t_depart = t if math.isnan(self.t_depart) else self.t_depart
        self.event("invalid_scenario", self.t_depart, reason=reason)
        self.end_reason = "invalid_scenario"
        self.t_end = self.t_depart

    def _start_ego(self) -> None:
        """The inserted truck and scripted vehicles take up their roles: observation and control start."""
        api, sc = self.api, self.sc
        for v in sc.vehicles:
            api.vehicle.setLaneChangeMode(v.id, 0)
            api.vehicle.setSpeed(v.id, v.speed_mps)
        x, y = self._road_position(EGO_ID)
        self.x_depart = x
        self.event("ego_inserted", self.t_depart, x=x, y=y, lane=sc.ego.lane, speed=api.vehicle.getSpeed(EGO_ID),
                   sumo_length=self.geom.length, sumo_width=self.geom.width)
        self.policy_cfg = cfg = policy_config(sc)
        # the manoeuvre's two lanes and those either side of the truck's (an evasion may go to either)
        lanes = tuple(sorted({sc.ego.lane, sc.target_lane, *(x for x in (sc.ego.lane - 1, sc.ego.lane + 1)
                                                            if 0 <= x < self.net.lanes)}))
        self.observer = Observer(api, self.net, EGO_ID, sc.simulation.sensing_range_m, lanes=lanes,
                                 trend=AccelTrend(sc.simulation.step_s, cfg.accel_trend_s, cfg.accel_hard_brake),
                                 frame=self.frame)
        self.observer.subscribe()
        self.control = EgoControl(api, EGO_ID, sc.simulation.lateral_mode, sc.simulation.step_s,
                                  sumo_driven=sc.planner.name == "sumo", frame=self.frame)
        self.control.setup()
        self.control.cruise(sc.ego.speed_mps)

    def _check_insertion(self) -> str:
        """Why the road does not look as the scenario says after the insertion ("" if it does)."""
        api, sc = self.api, self.sc
        step = sc.simulation.step_s
        wanted = [(EGO_ID, sc.ego.lane, sc.ego.depart_pos_m, sc.ego.speed_mps)]
        wanted += [(v.id, v.lane, sc.ego.depart_pos_m + v.offset_m, v.speed_mps) for v in sc.vehicles]
        present = set(api.vehicle.getIDList())
        for vid, lane, front, speed in wanted:
            if vid not in present:
                return f"SUMO did not insert {vid}"
            got_lane, pos, v = api.vehicle.getLaneIndex(vid), api.vehicle.getLanePosition(vid), api.vehicle.getSpeed(vid)
            expect = self._lane_pos(lane, front) + speed * step  # one step has passed
            if got_lane != lane or abs(pos - expect) > POSITION_TOL + abs(v - speed) * step:
                return f"{vid} is on lane {got_lane} at {pos:.1f} m, the scenario puts it on lane {lane} at {expect:.1f} m"
            if abs(v - speed) > SPEED_TOL:
                return f"{vid} drives {v:.1f} m/s, the scenario says {speed:.1f} m/s (it cannot keep that speed there)"
        return ""

    # ------------------------------------------------------------------ collisions
    def _poll_collisions(self, count_only: bool = False) -> int:
        cols = self.api.simulation.getCollisions()
        n_new = 0
        t = self.api.simulation.getTime()
        current = set()
        for c in cols:
            pair = (c.collider, c.victim)
            current.add(pair)
            if pair in self._col_pairs:
                continue  # the same contact, still overlapping
            if EGO_ID in pair and not count_only:
                ego_speed = c.colliderSpeed if c.collider == EGO_ID else c.victimSpeed
                rec = {"collider": c.collider, "victim": c.victim, "type": c.type, "lane": c.lane, "pos": c.pos,
                       "collider_speed": c.colliderSpeed, "victim_speed": c.victimSpeed, "ego_speed": ego_speed,
                       "relative_speed": abs(c.colliderSpeed - c.victimSpeed),
                       "other": c.victim if c.collider == EGO_ID else c.collider}
                self.collisions.append({"time": t, **rec})
                self.event("collision", t, **rec)
                n_new += 1
            else:
                self.other_collisions += 1
        self._col_pairs = current
        return n_new

    def _go_on(self, collided: int) -> bool:
        """Whether the run goes on after a step: a collision of the truck ends it (end reason
        ``collision``): nothing drives on through the other vehicle, no decision is taken after it."""
        if collided:
            self.end_reason = "collision"
        return not collided

    # ------------------------------------------------------------------ the loop
    def _policy_context(self) -> PolicyContext:
        from stplan.boundary import LTR_THRESHOLD, TRACKING_LIMIT_M
        from stplan.decision import decide

        sc, net, cfg = self.sc, self.net, self.policy_cfg
        self.truck = _vehicle("TruckModel")(payload_kg=sc.ego.payload_kg, mu=sc.ego.mu, payload_cg_m=sc.ego.payload_cg_m or None)
        self.plans = PlanService(self.paths, sc.ego.mu, sc.ego.payload_kg, cfg.plan_speed_step, self.truck.driver)
        self.aborts = AbortPaths(self.truck, LTR_THRESHOLD, TRACKING_LIMIT_M,
                                 road=None if self.frame.straight else net.reference)
        self.evasions = EvasionPaths(LTR_THRESHOLD, TRACKING_LIMIT_M, sc.simulation.step_s,
                                     road=None if self.frame.straight else net.reference)
        geom = LaneGeometry(net.lane_centres_y[sc.ego.lane], net.lane_centres_y[sc.target_lane],
                            net.lane_widths[sc.ego.lane], self.geom.width, self.geom.length, self.geom.front_to_rear_axle)
        self.event("policy", self.t_depart, **cfg.to_json())
        return PolicyContext(cfg, geom, sc.ego.mu, sc.ego.speed_mps, sc.simulation.step_s, decide, self.plans,
                             self.aborts, origin=sc.ego.lane, target=sc.target_lane,
                             max_decel=truck_brake_capacity(sc), evade=self._evade)

    def _evade(self, now: TruckNow, lane: int, decel: float):
        """The policy's evasion service: roll-checked evasive paths from the truck's state into ``lane``.

        A copy of the roll model in the truck's state (set at rest where SUMO has the truck when
        the model is not driving) drives each candidate with the brake demand ``decel`` held
        (:class:`stplan.evasion.EvasionPaths`); the policy gets the feasible ones.
        """
        twin = self.truck.copy()
        if not self.active:
            self._reset_truck(now.x_rear, now.y_rear, max(now.speed, 1.0), model=twin)
        return self.evasions(twin, float(self.net.lane_centres_y[lane]), float(decel))

    def _loop(self, bridge: bool) -> None:
        sc = self.sc
        sim = sc.simulation
        n_steps = int(math.ceil(sim.duration_s / sim.step_s))
        self.scripted = sorted([(v.change_at_s, v.id, "speed", v.change_to_kmh / 3.6) for v in sc.vehicles if v.change_at_s >= 0]
                               + [(v.lane_change_at_s, v.id, "lane", v.lane_change_to) for v in sc.vehicles
                                  if v.lane_change_at_s >= 0])
        if bridge:
            self.ctx = self._policy_context()
            self.pstate = PolicyState()
        else:
            from .sumo_changes import SumoChangeTracker

            self.sumo_changes = SumoChangeTracker(self.net.lane_centres_y, sc.ego.lane, sc.target_lane)
        self.active = False  # the roll model is being integrated
        self.model_settled = True  # ... and has settled at the end of its path
        self.st = None
        self.t_done = math.nan
        self.standing_since = math.nan
        self._sumo_emergency = False
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=n_steps, desc=f"{sc.name} [{sc.planner.name}, {sim.lateral_mode}]", unit="step",
                       file=sys.stderr, leave=False, mininterval=0.5)
        n_max = n_steps + int(math.ceil(MAX_OVERRUN_S / sim.step_s))
        try:
            for i in range(n_max + 1):
                if i >= n_steps and (i == n_max or not self._manoeuvre_under_way(bridge)):
                    self.end_reason = "duration"
                    break
                if not (self._bridge_step() if bridge else self._sumo_step()):
                    break
                if bar is not None:
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
        self.t_end = self.api.simulation.getTime()
        try:
            self.x_end = self._road_position(EGO_ID)[0]
        except Exception:  # noqa: BLE001 - the ego may have left the simulation
            self.x_end = math.nan
        self.event("end", self.t_end, reason=self.end_reason)

    def _manoeuvre_under_way(self, bridge: bool) -> bool:
        """A lane change or abort is being driven, or its after_change_s after the end is running."""
        if math.isfinite(self.t_done):
            return True
        if bridge:
            return self.active
        return any(e["event"] == "lane_change_start" for e in self.events)  # the sumo planner, not yet ended

    def _observe(self, t: float):
        while self.scripted and t - self.t_depart >= self.scripted[0][0]:
            _, vid, what, value = self.scripted.pop(0)
            if vid not in self.api.vehicle.getIDList():
                continue
            if what == "speed":
                self.api.vehicle.setSpeed(vid, value)
                self.event("scripted_speed_change", t, vehicle=vid, speed=value)
            else:  # a TraCI lane-change request executes with the lane-change mode 0 the vehicle has
                self.api.vehicle.changeLane(vid, int(value), 30.0)
                self.event("scripted_lane_change", t, vehicle=vid, lane=int(value))
        try:
            return self.observer.observe()
        except Exception as exc:  # the ego left the simulation
            raise SimulationError(f"the ego left the simulation at t = {t:.2f} s ({' '.join(str(exc).split())})") from None

    def _should_end(self, t: float, obs) -> bool:
        sim = self.sc.simulation
        road_end = self.net.length if self.frame.straight else self.net.reference.s_end
        if obs.x > road_end - ROAD_END_MARGIN:
            self.end_reason = "road_end"
        elif math.isfinite(self.t_done) and t - self.t_done >= sim.after_change_s:
            self.end_reason = "after_change"
        else:
            if obs.speed < 0.1 and not self.active:
                self.standing_since = t if math.isnan(self.standing_since) else self.standing_since
            else:
                self.standing_since = math.nan
            if t - self.standing_since >= STOPPED_S:
                self.end_reason = "stopped"
        return bool(self.end_reason)

    def _truck_now(self, obs) -> TruckNow:
        d_fr = self.geom.front_to_rear_axle
        if self.active and self.st is not None:
            st = self.st
            if self.frame.straight:
                return TruckNow(st.x, st.y, st.front_x, st.speed, settled=self.model_settled)
            return TruckNow(st.station, st.offset, self._front_station(st), st.speed, settled=self.model_settled)
        return TruckNow(obs.x - d_fr, obs.y, obs.x, obs.speed, settled=True)

    def _front_station(self, st) -> float:
        """Road station of the roll model's front bumper (curved road)."""
        return self._front_road(st)[0]

    def _front_road(self, st) -> tuple[float, float]:
        """(station, offset) of the roll model's front bumper (curved road), once per model state."""
        cached = getattr(self, "_front_cache", None)
        if cached is not None and cached[0] is st:
            return cached[1]
        sd = self.frame.of_world(st.front_x, st.front_y, hint=st.station + self.geom.front_to_rear_axle)
        self._front_cache = (st, sd)
        return sd

    def _station(self, st) -> float:
        """Road station of the roll model's rear axle (world x on the straight road)."""
        return st.x if self.frame.straight else st.station

    def _bridge_step(self) -> bool:
        api = self.api
        t = api.simulation.getTime()
        obs = self._observe(t)
        if self._should_end(t, obs):
            return False
        self._watch_braking(t, obs)
        now = self._truck_now(obs)
        kappa = (0.0,) if self.frame.straight else self._curvature_ahead(now)
        res = policy_step(self.pstate, StepInput(t, obs, now, kappa), self.ctx)
        self.pstate = res.state
        for kind, data in res.events:
            self.event(kind, t, **data)
            if kind in ("lane_change_end", "evasion_end"):
                self.t_done = t
        if not self._apply(res.action, obs, t):
            self._record(t + self.sc.simulation.step_s, obs, res.record)
            return False
        api.simulationStep()
        hit = self._poll_collisions()
        self._record(t + self.sc.simulation.step_s, obs, res.record)
        return self._go_on(hit)

    def _curvature_ahead(self, now: TruckNow) -> tuple[float, ...]:
        """The road's curvature range over the stretch a change started now would cover.

        From the path's start (the run-in ahead of the rear axle) over the longest candidate
        plus the settling after it, of the origin lane's centre line; a curvature that changes
        there (a clothoid) is judged at both ends of its range.
        """
        v = max(now.speed, 1.0)
        lo, hi = change_stretch(now.x_rear + lead_in(v, self.truck.driver), v, self.sc.simulation.after_change_s)
        return change_curvatures(self.frame.curvature_range(lo, hi), self.net.lane_centres_y[self.sc.ego.lane])

    def _watch_braking(self, t: float, obs) -> None:
        """Log SUMO's own braking of the truck beyond the service deceleration (an emergency), with its cause."""
        hard = obs.accel < -(self.sc.policy.service_decel_mps2 + 0.05) and not self.active
        if hard and not self._sumo_emergency:
            ld = obs.leader(self.sc.ego.lane)
            cause = f"SUMO car following behind {ld.id} at {ld.gap:.1f} m, {ld.speed:.1f} m/s" if ld.present else "SUMO"
            self.event("emergency_braking", t, decel=-obs.accel, cause=cause, by="sumo")
        self._sumo_emergency = hard

    def _apply(self, action, obs, t: float) -> bool:
        """Apply the policy's action for the next step; False when the roll model ended the run.

        SUMO moves the truck for ``cruise`` / ``hold`` (``EgoControl``), the roll model for
        ``manoeuvre`` (:meth:`_drive_model`). A new kind (e.g. an in-lane ``brake`` driven by the
        roll model on a lane-keeping path) is one more branch here; an unknown kind is an error.
        """
        dt = self.sc.simulation.step_s
        if action.start is not None:
            self._begin(action.start, obs)
        sumo_side = {"cruise": self.control.cruise, "hold": self.control.hold}  # SUMO moves the truck
        if action.longitudinal in sumo_side:
            self.active = False
            self.st = None
            sumo_side[action.longitudinal](action.speed)
            return True
        if action.longitudinal == "brake" and not self.active:
            self._begin_braking(obs)
        elif action.longitudinal not in ("brake", "manoeuvre"):  # a new kind must be applied, not driven as a cruise
            raise SimulationError(f"the runner cannot apply the policy's longitudinal action {action.longitudinal!r}")
        return self._drive_model(action, obs, t, dt)

    def _begin_braking(self, obs) -> None:
        """The policy takes the brakes: the roll model starts at rest where SUMO has the truck and
        keeps its lane (the lane's line through the rear axle) while it brakes."""
        import numpy as np

        from stplan.path import ReferencePath

        s_rear = obs.x - self.geom.front_to_rear_axle
        self._reset_truck(s_rear, obs.y, max(obs.speed, 1.0))
        x = s_rear + np.linspace(-20.0, 1500.0, 1521)
        zero = np.zeros_like(x)
        lane = ReferencePath.from_function(x, np.full_like(x, obs.y), zero, zero, name="lane")
        self.truck.set_path(lane, road=None if self.frame.straight else self.net.reference)
        self.active = True
        self.model_settled = True  # straight running (steady cornering) in its lane: nothing to settle
        self.st = self.truck.state()

    def _drive_model(self, action, obs, t: float, dt: float) -> bool:
        """The roll model drives the truck for one step (its path; a brake demand is the physics' to
        achieve: the air brakes' lag, the tyres' friction, ABS); its pose goes to SUMO."""
        brake = action.braking.decel
        if action.longitudinal == "brake" or brake > 0.0:
            self.st = st = self.truck.advance(dt, decel=brake)
        else:
            self.st = st = self.truck.advance(dt, max(action.speed, 1.0))
        if st.status != "ok":
            # rollover / jackknife / loss of path: a result of the run, not a failure of it
            self.event("vehicle_model_terminal", t + dt, status=st.status, x=st.x, y=st.y)
            self.vehicle_status = st.status
            self.end_reason = f"vehicle_{st.status}"
            return False
        if self.frame.straight:
            self.control.put_pose(obs.x, obs.y, st.front_x, st.front_y, st.heading)
        else:
            s_f, d_f = self._front_road(st)
            self.control.put_pose(obs.x, obs.y, s_f, d_f, st.heading, lane=obs.lane, world=(st.front_x, st.front_y))
        man = self.pstate.man
        if not self.model_settled and man is not None and self._station(st) >= man.x_end and self._settled(st, man.y_goal):
            self.model_settled = True
            self.event("settled", t + dt, manoeuvre=man.kind, after_s=t + dt - man.t_start)
        return True

    def _begin(self, man, obs) -> None:
        """Hand a new manoeuvre path to the roll model (starting it settled if it was not running)."""
        if not self.active:
            self._reset_truck(obs.x - self.geom.front_to_rear_axle, obs.y, max(man.speed, 1.0))
        if self.frame.straight:
            self.truck.set_path(with_straight_tail(man.path))
        else:  # the path's x are stations along the road, its y offsets from the reference line
            self.truck.set_path(with_straight_tail(man.path), road=self.net.reference)
            if man.kind == "lane_change":
                from stplan.frenet import FrenetPath

                # the world curve's mean |curvature|, road and manoeuvre together (docs/road.md)
                self.path_world_curvature = float(FrenetPath(self.net.reference, man.path).mean_abs_curvature)
        self.active = True
        self.model_settled = False
        self.st = self.truck.state()

    def _reset_truck(self, s_rear: float, d_rear: float, speed: float, model=None) -> None:
        """Start the roll model (``model``: a copy of it) at rest at the rear axle's (station, offset):
        straight running on the straight road, steady cornering on the lane's curvature on a curve
        (the path starts from it)."""
        truck = self.truck if model is None else model
        if self.frame.straight:
            truck.reset(s_rear, d_rear, 0.0, speed)
            return
        # steady cornering heads the tractor a little into the curve: place the rear axle so that the
        # model's front bumper is where SUMO's is (two corrections: < 1 mm), or SUMO would be commanded a
        # speed step to close the gap on the first step
        s_front = s_rear + self.geom.front_to_rear_axle
        for _ in range(3):
            x, y, heading = self.frame.to_world(s_rear, d_rear)
            st = truck.reset(x, y, heading, speed, curvature=self._lane_curvature(s_rear, d_rear))
            s_rear += s_front - self._front_station(st)

    def _lane_curvature(self, s: float, d: float) -> float:
        """Curvature of the line at offset ``d`` from the reference at station ``s`` [1/m]."""
        return lane_curvature(self.frame.curvature(s), d)

    def _settled(self, st, y_goal: float) -> bool:
        """The roll model is at rest on the goal lane: straight running, or steady cornering on a curve."""
        s = SETTLED if self.frame.straight else SETTLED_CURVE
        ref = self._steady(st)
        return (max(abs(st.ltr_tractor - ref["ltr_tractor"]), abs(st.ltr_trailer - ref["ltr_trailer"]),
                    abs(st.ltr_total - ref["ltr_total"])) < s["ltr"]
                and abs(st.yaw_rate - ref["yaw_rate"]) < s["yaw"] and abs(st.yaw_rate_trailer - ref["yaw_rate_trailer"]) < s["yaw"]
                and abs(st.steer - ref["steer"]) < s["steer"] and abs(self._offset(st) - y_goal) < s["y"]
                and abs(st.articulation - ref["articulation"]) < s["steer"])

    def _offset(self, st) -> float:
        return st.y if self.frame.straight else st.offset

    def _steady(self, st) -> dict[str, float]:
        """The roll model's values at rest where the truck is (zero on the straight road)."""
        if self.frame.straight:
            return _AT_REST
        return self.cornering.at(self._lane_curvature(st.station, st.offset), st.speed)

    # ------------------------------------------------------------------ the sumo planner
    def _sumo_step(self) -> bool:
        api, sc = self.api, self.sc
        t = api.simulation.getTime()
        obs = self._observe(t)
        if self._should_end(t, obs):
            return False
        self._watch_braking(t, obs)
        api.simulationStep()
        hit = self._poll_collisions()
        self._record(t + sc.simulation.step_s, obs, {"policy_mode": "sumo"})
        ex, ey = self._road_position(EGO_ID)
        self.sumo_lat.append((t + sc.simulation.step_s, ex, ey, self._sumo_angle(ex, ey), api.vehicle.getSpeed(EGO_ID)))
        self._detect_sumo_change(t + sc.simulation.step_s, ex, ey)
        return self._go_on(hit)

    def _sumo_angle(self, s_front: float, d_front: float) -> float:
        """SUMO's angle of the ego [deg], relative to the road on a curve.

        SUMO's angle is the direction from the rear bumper to the front bumper; on a curve it is
        taken relative to the road's heading at the middle of that chord (docs/sumo_notes.md#curved-roads).
        """
        ang = self.api.vehicle.getAngle(EGO_ID)
        if self.frame.straight:
            return ang
        road = self.frame.to_world(s_front - 0.5 * self.geom.length, d_front)[2]
        return (ang + math.degrees(road)) % 360.0

    def _detect_sumo_change(self, t: float, x: float, y: float) -> None:
        """The ``sumo`` planner: its lane changes from SUMO's lateral motion (sumo_bridge/sumo_changes.py)."""
        step = self.sumo_changes.update(t, x, y)
        if step.lc_mode is not None:  # to the requested side only, and only one change
            self.api.vehicle.setLaneChangeMode(EGO_ID, step.lc_mode)
        if step.start:
            lead = self.rows[-1].get("origin_leader_gap", math.nan) if self.rows else math.nan
            self.event("lane_change_start", t, x=x, rear_x=x - self.geom.front_to_rear_axle, y=y, by="sumo",
                       speed=self.sumo_lat[-1][4], gap_leader=lead, lane=self.sc.ego.lane, target_lane=self.sc.target_lane)
        if step.finished is not None:
            self.event("sumo_lane_change", t, by="sumo", **step.finished.as_event())
        if step.abort:
            self.event("lane_change_abort", t, x=x, y=y, by="sumo", reason="SUMO moved back (or past the target lane)")
        if step.end:
            self.event("lane_change_end", t, x=x - self.geom.front_to_rear_axle, front_x=x, y=y, by="sumo",
                       duration=step.finished.t_end - step.finished.t_start, distance=step.finished.x_end - step.finished.x_start)
            self.t_done = t

    def _replay(self) -> None:
        """Track SUMO's own lane change with the driver + roll model (see the module docstring)."""
        if len(self.sumo_lat) < 8:
            return
        import numpy as np

        sc = self.sc
        d_fr = self.geom.front_to_rear_axle
        t, xf, yf, ang, v = np.array(self.sumo_lat).T
        heading = np.radians(90.0 - ang)
        xr = xf - d_fr * np.cos(heading)
        yr = yf - d_fr * np.sin(heading)
        # run-in: straight line before the first sample so the preview has something to see
        pre_x = np.linspace(xr[0] - 60.0, xr[0] - 0.5, 30)
        path = replay_path(np.concatenate([pre_x, xr]), np.concatenate([np.full(30, yr[0]), yr]))
        self.truck = truck = _vehicle("TruckModel")(payload_kg=sc.ego.payload_kg, mu=sc.ego.mu,
                                                    payload_cg_m=sc.ego.payload_cg_m or None)
        self._reset_truck(float(xr[0]), float(yr[0]), max(float(v[0]), 1.0))
        if self.frame.straight:
            truck.set_path(path)
        else:
            truck.set_path(path, road=self.net.reference)
        self.replay_path = path
        self.active = True
        for i, row in enumerate(self.rows[:len(t)]):
            self.st = st = truck.advance(sc.simulation.step_s, max(float(v[i]), 1.0))
            if st.status != "ok":
                self.vehicle_status = st.status
                break
            row.update(self._truck_row(None))
            row.update(ref_y=float(path.y_at(self._station(st))), sumo_x=xf[i], sumo_y=yf[i], sumo_angle=ang[i])
        self.active = False

    # ------------------------------------------------------------------ rows
    def _truck_row(self, obs) -> dict[str, Any]:
        """The truck's columns of a row: the roll model's state while it drives, else its state at rest.

        Positions are in the road frame (station, offset; world x, y on the straight road) with
        the world position beside them; on a curve "at rest" is steady cornering (sumo_bridge/cornering.py).
        """
        if self.active and self.st is not None:
            st = self.st
            row = _truck_columns(st)
            man = self.pstate.man if hasattr(self, "pstate") else None
            s_r = self._station(st)
            row["ref_y"] = float(man.path.y_at(s_r)) if man is not None else math.nan
            if not self.frame.straight:
                s_f, d_f = self._front_road(st)
                s_t, d_t = self.frame.of_world(st.trailer_x, st.trailer_y, hint=st.station - 10.0)
                row.update(x=st.station, y=st.offset, front_x=s_f, front_y=d_f, trailer_x=s_t, trailer_y=d_t,
                           heading=st.heading - self.frame.to_world(st.station, st.offset)[2])
            row.update(world_x=st.x, world_y=st.y, road_curvature=self.frame.curvature(s_r))
            return row
        now = self.observer.ego_now()  # after the step: the subscription already holds it
        ex, ey, v = now if now is not None else (obs.x, obs.y, obs.speed)  # None: the ego is gone (end of the road)
        xr = ex - self.geom.front_to_rear_axle
        row = _straight_columns(xr, ey, ex, v)
        wx, wy, _ = self.frame.to_world(xr, ey)
        row.update(world_x=wx, world_y=wy, road_curvature=self.frame.curvature(xr))
        if not self.frame.straight:
            # the steady-cornering table has no values below 2 m/s (a truck braking to a stop on a curve): the
            # values at CORNERING_MIN_SPEED, whose load transfer is < 0.01 at the shipped curves, stand for them
            at = self.cornering.at(self._lane_curvature(xr, ey), max(v, CORNERING_MIN_SPEED))
            row.update({k: val for k, val in at.items() if k in row})
        return row

    def _record(self, t: float, obs, policy: dict) -> None:
        row: dict[str, Any] = {"time": t, "state": policy.get("policy_mode", "")}
        row.update(self._truck_row(obs))
        row["lane"] = obs.lane
        row["obs_x"], row["obs_y"], row["obs_speed"], row["obs_accel"] = obs.x, obs.y, obs.speed, obs.accel
        for key in ("E_r", "E_ra", "E_steer", "D_safe", "D_sp"):
            row[key] = policy.get(key, math.nan)
        row["change"] = bool(policy.get("change", False))
        for key in ("brake_point_gap", "start_gap_needed", "progress", "braking"):
            row[key] = policy.get(key, math.nan)
        for tag, lane in (("origin", self.sc.ego.lane), ("target", self.sc.target_lane)):
            for role, nb in (("leader", obs.leader(lane)), ("follower", obs.follower(lane))):
                row[f"{tag}_{role}_id"] = nb.id
                row[f"{tag}_{role}_gap"] = nb.gap if nb.present else math.nan
                row[f"{tag}_{role}_speed"] = nb.speed
                row[f"{tag}_{role}_accel"] = self.observer.measured_accel.get(nb.id, math.nan)
                row[f"{tag}_{role}_accel_trend"] = nb.accel
        row["min_gap"] = obs.min_gap if math.isfinite(obs.min_gap) else math.nan
        row["ttc"] = obs.min_ttc if math.isfinite(obs.min_ttc) else math.nan
        row["ttc_id"], row["ttc_role"] = obs.min_ttc_id, obs.min_ttc_role
        row["drac"] = obs.max_drac
        row["n_neighbours"] = obs.n_vehicles
        self.rows.append(row)


_AT_REST = dict.fromkeys(("ltr_tractor", "ltr_trailer", "ltr_total", "yaw_rate", "yaw_rate_trailer", "steer",
                          "articulation"), 0.0)


def _truck_columns(st) -> dict[str, Any]:
    return dict(x=st.x, y=st.y, heading=st.heading, front_x=st.front_x, front_y=st.front_y, speed=st.speed, steer=st.steer,
                steer_wheel_deg=rad_to_deg(st.steer_wheel), yaw_rate=st.yaw_rate, yaw_rate_trailer=st.yaw_rate_trailer,
                lat_acc=st.ay_tractor, lat_acc_trailer=st.ay_trailer, articulation=st.articulation,
                roll_tractor=st.roll_tractor, roll_trailer=st.roll_trailer, ltr_tractor=st.ltr_tractor,
                ltr_trailer=st.ltr_trailer, ltr_total=st.ltr_total, ltr_rear_axle=st.ltr_rear_axle,
                ltr_max_abs=st.ltr_max_abs, wheel_lift=st.wheel_lift, cross_track=st.cross_track,
                trailer_x=st.trailer_x, trailer_y=st.trailer_y)


def _straight_columns(x: float, y: float, front_x: float, speed: float) -> dict[str, Any]:
    """The roll model's equilibrium values of straight running (it is not integrated there)."""
    zeros = ("steer", "steer_wheel_deg", "yaw_rate", "yaw_rate_trailer", "lat_acc", "lat_acc_trailer", "articulation",
             "roll_tractor", "roll_trailer", "ltr_tractor", "ltr_trailer", "ltr_total", "ltr_rear_axle", "ltr_max_abs",
             "cross_track")
    return dict(x=x, y=y, heading=0.0, front_x=front_x, front_y=y, speed=speed, **dict.fromkeys(zeros, 0.0),
                wheel_lift=False, trailer_x=math.nan, trailer_y=y, ref_y=math.nan)


def run_scenario(scenario: Scenario, out_dir: str | Path, progress: bool = False, *, gui: bool | GuiOptions = False,
                 raise_on_error: bool = False, overwrite: bool = False, inputs: RunInputs | None = None) -> dict[str, Any]:
    """Run one scenario in SUMO and write its run folder.

    Parameters
    ----------
    scenario : Scenario
        From :func:`sumo_bridge.load_scenario`.
    out_dir : path
        Run folder to write: new, empty, or (with ``overwrite``) an earlier run folder.
        Built in ``<out_dir>.partial`` and swapped in at the end (:mod:`sumo_bridge.runfolder`);
        a failed run never replaces a successful one (it goes to ``<out_dir>.failed``).
    progress : bool
        Show a progress bar on stderr (simulated seconds up to the expected end of the run).
    gui : bool or GuiOptions
        Run with traci + sumo-gui instead of libsumo (needs a display); True closes
        sumo-gui at the end, :class:`~sumo_bridge.session.GuiOptions` sets the delay, keeps
        the window open or takes a screenshot.
    raise_on_error : bool
        Raise :class:`stplan.errors.SimulationError` after writing the folder of a failed
        run, instead of returning its summary.
    overwrite : bool
        Replace an earlier run folder at ``out_dir`` (``--overwrite``); without it an
        existing non-empty ``out_dir`` is refused before anything runs.
    inputs : RunInputs, optional
        Where the net and the saved warm-up state live (default: in the run folder; a batch
        keeps them in its ``shared/`` folder) or which ones to use (a replay);
        :mod:`sumo_bridge.traffic_state`.

    Returns
    -------
    dict
        The summary (also in ``summary.json``): ``status`` (did the software run: "ok" or
        "failed" with ``error``), ``outcome`` (what happened to the truck: success,
        no_change, aborted, wheel_lift, rollover, off_path, collision, invalid_scenario,
        failed), the table 5-8 metrics, safety measures, timings, ``boundary`` (the one
        actually used), ``warnings`` (every fallback, one line each) and ``run_dir`` (where
        the folder went); see ``summary_fields.json`` in the run folder.

    Raises
    ------
    InputError, ArtefactError, EnvironmentFault
        Before anything is written: the output folder may not or cannot be written, an
        artefact is broken, SUMO or the display is missing (:mod:`sumo_bridge.preflight`);
        ``EnvironmentFault`` also when the run folder cannot be written at the end (a full
        disk): its partial folder is removed and ``out_dir`` stays as it was.
    """
    from .preflight import check_run

    if not isinstance(scenario, Scenario):
        raise InputError(f"run_scenario needs a Scenario (from load_scenario), got {type(scenario).__name__}")
    check_run(scenario, out_dir, gui=gui, overwrite=overwrite)
    folder = RunFolder(out_dir, overwrite=overwrite)
    try:
        summary, error = _execute(scenario, folder, progress, gui, inputs)
        dest = folder.destination(summary.get("status") == "ok")
        summary["run_dir"] = str(dest)
        folder.finish(summary)
    except BaseException as exc:
        folder.discard()
        if is_environment_error(exc):
            raise EnvironmentFault(f"cannot write the run folder {out_dir}: {describe_os_error(exc)}; "
                                   "nothing was kept and an earlier folder there is unchanged") from None
        raise
    for message in summary.get("warnings", ()):
        warnings.warn(message, RunWarning, stacklevel=2)
    if error is not None and raise_on_error:
        raise error if isinstance(error, StplanError) else SimulationError(str(error))
    return summary


class RunWarning(UserWarning):
    """A run fell back to something other than what its scenario asked for (the summary's ``warnings``)."""


def _execute(scenario: Scenario, folder: RunFolder, progress: bool, gui, inputs) -> tuple[dict[str, Any], StplanError | None]:
    """Run the loop and write the outputs into the partial folder; the summary and the run's error."""
    from .progress import RunProgress

    run = _Run(scenario, folder, False, gui, inputs)
    folder.write_text("scenario.toml", dump_toml(scenario_to_dict(scenario)))
    t0 = _time.perf_counter()
    error: StplanError | None = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            with RunProgress(run, scenario, ROAD_END_MARGIN, enabled=progress):
                summary = {"status": "ok", **run.execute()}
        except StplanError as exc:
            error = exc
            summary = failed_summary(run, " ".join(str(exc).split()), type(exc).__name__)
        except Exception as exc:  # SUMO (TraCIException, FatalTraCIError) or a bug: recorded, not lost
            if is_environment_error(exc):
                raise  # a full or read-only disk: nothing of the run can be kept
            detail = first_error_line(getattr(run, "log", None)) or f"{type(exc).__name__}: {' '.join(str(exc).split())}"
            error = SimulationError(f"simulation failed: {detail}")
            summary = failed_summary(run, str(error), type(exc).__name__)
            summary["traceback"] = traceback.format_exc(limit=8)
    summary["wall_time_s"] = _time.perf_counter() - t0
    summary["scenario"] = scenario.name
    _record_boundary(run, summary, caught)
    error = _write_outputs(run, folder, summary) or error
    return summary, error


def _record_boundary(run: _Run, summary: dict[str, Any], caught) -> None:
    """The boundary actually used, and every fallback of the run as one warning line each."""
    msgs: list[str] = []
    paths = run.paths
    for note in (paths.notes if paths is not None else ()):
        msgs.append(note)
    for w in caught:
        if not issubclass(w.category, UserWarning):  # numerics, deprecations: not a fallback, shown as they were
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
            continue
        if type(w.message).__name__ == "RollModelMismatchWarning" and paths is not None and paths.notes:
            continue  # said by the note that the surrogate was not used
        msgs.append(" ".join(str(w.message).split()))
    boundary = getattr(getattr(paths, "planner", None), "boundary", None)
    if hasattr(boundary, "used") and summary.get("boundary") is not None:
        summary["boundary"] = boundary.used()
        summary["boundary_fallback_candidates"] = int(boundary.judged.get("fallback", 0))
    summary["warnings"] = list(dict.fromkeys(msgs))


def _input_keys(run_dir: Path, net: Network, state) -> dict[str, Any]:
    """Summary keys naming the run's net and saved state (paths relative to the run folder)."""
    import hashlib
    import os

    def rel(p: Path) -> str:
        return Path(os.path.relpath(Path(p).absolute(), Path(run_dir).absolute())).as_posix()

    keys: dict[str, Any] = {"warmup_source": "state" if state is not None else "none", "net_file": rel(net.net_file),
                            "net_sha256": hashlib.sha256(Path(net.net_file).read_bytes()).hexdigest()}
    if state is not None:
        keys.update(state_file=rel(state.file), state_key=state.key, state_sha256=state.sha256, state_time_s=state.time_s)
    return keys


def _write_outputs(run: _Run, folder: RunFolder, summary: dict[str, Any]) -> StplanError | None:
    """Time series, column and summary-field descriptions, versions; a failure is put in the summary.

    A full or read-only file system is not a failure of the run: it is raised (the caller
    discards the partial folder and reports the environment fault).
    """
    from .summary import SUMMARY_FIELDS

    try:
        if run.rows:
            import pandas as pd

            df = getattr(run, "df", None)
            folder.write_table("timeseries.parquet", df if df is not None else pd.DataFrame(run.rows))
        folder.write_json("columns.json", TIMESERIES_COLUMNS)
        folder.write_json("summary_fields.json", SUMMARY_FIELDS)
        extra = {}
        if run.paths is not None:
            extra = {"artefacts": run.paths.artefacts, "boundary": run.paths.boundary_name, "notes": run.paths.notes}
        folder.write_json("versions.json", versions(extra))
    except Exception as exc:  # noqa: BLE001 - writing outputs failed: say so in the summary
        if is_environment_error(exc):
            raise
        if summary.get("status") == "ok":
            summary.update(status="failed", outcome="failed", error=f"writing outputs failed: {exc}")
            return SimulationError(summary["error"])
    return None
