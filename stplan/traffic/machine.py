"""The lane-change policy of the truck as an explicit state machine (no simulator inside).

States (``PolicyState.mode``)::

    cruise    no slower leader: the traffic simulator drives the truck at its set speed
    approach  a slower leader ahead, still beyond the braking point (the simulator drives
              until the decision wants a change, then the truck holds its speed; in the
              paper's start reading it holds its speed exactly, down to eq 6's safety distance)
    follow    at or inside the braking point without a started change: with a change wanted
              the truck brakes itself down to the leader's speed at the following gap
              (service braking), then, or without one, the simulator's car following drives
              (in approach and follow the set speed is capped at the speed the roll boundary
              allows the change at, when that is lower: speed as part of the plan)
    changing  driving a lane-change path (the roll model moves the truck)
    aborting  driving an abort-back path to the origin lane
    done      the change is complete (the roll model settles, then the simulator drives)
    evading   an evasive change into an adjacent lane, braking on (the roll model moves the truck)

In every mode but changing/aborting/evading the policy takes the brakes from the simulator
(action ``brake``, the roll model brakes in the lane) when the lane's leader needs more than
service braking, when it is a stopped or slow obstacle that needs braking, or when the change
past such an obstacle needs a lower speed; it evades when even the road's friction is not
enough (:func:`_guard`, docs/traffic_policy.md#emergencies).

Transitions, each a rule of :mod:`stplan.traffic.rules`::

    cruise/approach/follow -> changing   the decision wants the change, the gap is inside the
                                         start window, a roll-feasible path clears the leader
                                         and the target lane passes the *enter* thresholds
    changing -> aborting                 a predicted conflict with the target-lane follower or a
                                         vehicle alongside there (below the *keep* thresholds), once
                                         per attempt, before
                                         half the offset, with a roll-checked abort path and a
                                         safe origin lane; otherwise the change is completed
    changing -> done                     the rear axle reaches the end of the path
    aborting -> follow                   the abort path ends; a new attempt may follow
    cruise/approach/follow/done -> evading   braking at the friction limit after the lag cannot
                                         avoid the leader, an adjacent lane passes the *emergency*
                                         thresholds and a roll-checked evasion path clears it
    evading -> done                      the evasion path ends
    any pre-change state -> cruise       the leader is no longer slower

:func:`step` is a pure function of the state, one step's input and the context (settings,
lane geometry and the services the caller provides: the fuzzy decision, the planner, the
abort-path check and the evasive paths). Everything a service needs comes in as an argument
(the planner gets the road curvature of the :class:`StepInput`), and what it tried comes back
in its answer and goes out in the events (``abort_candidates``, ``evasion_candidates``): the
caller never reads state back from its services. It returns the next state, the action to
apply and the events to log.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Callable

from stplan.decision import DecisionConfig

from .config import PolicyConfig
from .observation import Neighbour, Observation
from .prediction import PathProfile, time_to_collision
from .braking import leader_braking, measured_braking, needed_decel, smooth_decel
from .reservation import Claim, first_conflict, start_claim
from .rules import (Braking, LaneVerdict, approach_decel, assess_lane, braking_point_gap, clear_gap_needed, lateral_clearance,
                    manoeuvre_braking)

__all__ = ["CRUISE", "APPROACH", "FOLLOW", "CHANGING", "ABORTING", "DONE", "EVADING", "MODES", "LaneGeometry", "PathOption",
           "PlanResult", "AbortResult", "Manoeuvre", "PolicyState", "TruckNow", "StepInput", "Action", "PolicyContext", "StepResult",
           "step"]

CRUISE, APPROACH, FOLLOW, CHANGING, ABORTING, DONE = "cruise", "approach", "follow", "changing", "aborting", "done"
EVADING = "evading"
MODES = (CRUISE, APPROACH, FOLLOW, CHANGING, ABORTING, DONE, EVADING)
_G = 9.81  # [m/s^2]
_ROAD_GRIP = 0.8  # share of mu g another vehicle is assumed to brake with on this road (EMERGENCY follower) [-]
_SLOW_STEP = 2.0  # speeds tried below the truck's for a change past a stopped vehicle [m/s]
_LOOKAHEAD_M = 60.0  # the decision is evaluated once the gap is within the braking point plus this [m]
_D_DEC = DecisionConfig().d_dec  # eq 7's decision distance [m] of the decision ctx.decide makes (its default config)
_BISECT = 7  # bisection steps for the anticipated start gap (< 0.3 m on a 40 m bracket)
_DECIDE_EVERY_S = 0.5  # the anticipated decision is re-evaluated this often until it fires [s]
_MATCHED_MPS = 0.3  # closing in on the leader by less than this, the truck has matched its speed [m/s]


@dataclass(frozen=True)
class LaneGeometry:
    """The two lanes of the manoeuvre and the truck's SUMO footprint."""

    y_origin: float  # origin-lane centre [m]
    y_target: float  # target-lane centre [m]
    lane_width: float  # [m]
    ego_width: float  # [m]
    ego_length: float  # front bumper to trailer rear [m]
    front_to_rear_axle: float  # front bumper to the tractor's rear-axle centre [m]

    @property
    def offset(self) -> float:
        return self.y_target - self.y_origin

    @property
    def intrusion_offset(self) -> float:
        """Lateral offset of the footprint when it starts to occupy the neighbouring lane [m]."""
        return self.lane_width / 2.0 - self.ego_width / 2.0 + 0.05


@dataclass(frozen=True, eq=False)
class PathOption:
    """A roll-feasible candidate of a plan, in the canonical frame (starts at (0, 0))."""

    index: int
    path: Any  # stplan.path.ReferencePath of the rear axle
    cost: float
    profile: PathProfile
    # () -> dict with "ok": the roll model's check of this option before it is committed (the plan-level
    # guarantee, stplan.plancheck; memoised by the service); None: none needed (a physics-judged option)
    check: Callable[[], dict] | None = None

    @classmethod
    def of(cls, index: int, path, cost: float, check: Callable[[], dict] | None = None) -> "PathOption":
        return cls(index, path, float(cost), PathProfile.of(path, 0.0), check)


@dataclass(frozen=True, eq=False)
class PlanResult:
    """The planner's answer at one speed: the feasible options, cheapest first."""

    speed: float  # speed planned for [m/s] (>= the truck's)
    lead_in: float  # straight run-in from the rear axle to the path start the boundary assumed [m]
    options: tuple[PathOption, ...]
    reason: str = ""  # why there is no option
    info: dict = field(default_factory=dict)  # for the plan event
    slow_to: float = math.nan  # no option at this speed: the highest lower speed at which there is one [m/s]; nan: none known


@dataclass(frozen=True, eq=False)
class AbortResult:
    """The abort service's answer: an abort path inside the roll boundary, or None, and what it tried.

    ``candidates`` are the roll model's verdicts on every abort path tried, shortest first; the
    policy puts them into its ``lane_change_abort`` / ``lane_conflict`` event (``abort_candidates``).
    """

    path: Any  # world-frame ReferencePath back to the origin lane, or None: no candidate is inside the boundary
    candidates: tuple[dict, ...] = ()


@dataclass(frozen=True, eq=False)
class Manoeuvre:
    """A path being driven (world frame)."""

    kind: str  # "lane_change", "abort" or "evasion"
    path: Any  # world-frame ReferencePath of the rear axle
    profile: PathProfile  # lateral progress from y_from
    speed: float  # commanded speed [m/s]
    y_from: float
    y_goal: float
    t_start: float
    x_start: float  # rear-axle x at the start [m]
    option: int = -1  # index of the cluster candidate (lane changes, evasions)
    decel: float = 0.0  # braking demand the path was roll-checked with (evasions) [m/s^2]
    lane: int = -1  # the goal lane's index (evasions); -1: the context's target / origin lane

    @property
    def x_end(self) -> float:
        return self.profile.x_end


@dataclass(frozen=True)
class PolicyState:
    """Everything the policy remembers between steps."""

    mode: str = CRUISE
    attempt: int = 0  # lane-change attempts started
    aborts: int = 0  # aborts in the current attempt
    decided: bool = False  # the decision wants a change (logged once per episode)
    retry_at: float = -math.inf  # no new attempt before this time [s]
    man: Manoeuvre | None = None
    postponed: tuple[str, ...] = ()  # causes of postponement logged since the decision (each once)
    conflict_logged: bool = False
    done_at: float = math.nan
    leader: str = ""  # the slower leader the decision is about
    d_sp: float = math.nan  # start distance D_sp of the latched decision [m]
    next_decision_at: float = -math.inf  # [s]
    speed_cap: float = math.inf  # the roll boundary allows the change only at or below this speed [m/s]
    brake_cmd: float = 0.0  # the last braking command (or the measured braking while the simulator drives) [m/s^2]
    brake_hist: tuple[float, ...] = ()  # the last brake_lag_s of those, oldest first: in flight [m/s^2]
    braking: bool = False  # the policy has taken the brakes from the simulator (action "brake")
    emergency: bool = False  # an emergency braking episode is under way (logged once)
    # a change past a stopped vehicle is planned at this lower speed [m/s]; 0: none found; nan: not searched
    change_speed: float = math.nan


@dataclass(frozen=True)
class TruckNow:
    """The truck as the caller knows it at the start of the step."""

    x_rear: float  # rear-axle centre x [m]
    y_rear: float  # [m]
    x_front: float  # front-bumper x [m]
    speed: float  # [m/s]
    settled: bool = True  # the roll model is at rest on a straight line
    # while the simulator drives: its deceleration of the last step [m/s^2] (a model started now, e.g. an
    # evasion's roll-checked twin, starts with its brakes applied at it); 0 while the model drives
    braking: float = 0.0


@dataclass(frozen=True)
class StepInput:
    t: float  # [s]
    obs: Observation
    truck: TruckNow
    # the road's curvatures [1/m] a change starting now is judged at (the origin lane centre's over the stretch
    # the change would cover, stplan.transitions.change_curvatures; both ends of a range that changes); the
    # policy hands them to every plan it asks for. (0.0,): the straight road
    road_curvature: tuple[float, ...] = (0.0,)
    # the target-lane claims other controlled trucks hold (stplan.traffic.reservation): a start whose own claim
    # conflicts with one of them finds its target lane reserved
    claims: tuple[Claim, ...] = ()


@dataclass(frozen=True)
class Action:
    """What the caller applies this step."""

    # "cruise" (the simulator drives, set speed `speed`), "hold" (exactly `speed`), "manoeuvre" (the roll
    # model drives the manoeuvre's path), "brake" (the roll model brakes in the lane at braking.decel on a
    # lane-keeping path; `speed` is the speed after this step at that deceleration)
    longitudinal: str
    speed: float  # [m/s]
    start: Manoeuvre | None = None  # a path to hand to the roll model now
    braking: Braking = Braking()


@dataclass(frozen=True)
class PolicyContext:
    """Settings, geometry and the services the policy calls."""

    cfg: PolicyConfig
    geom: LaneGeometry
    mu: float
    v_set: float  # set (cruise) speed [m/s]
    dt: float  # step [s]
    decide: Callable[..., Any]  # stplan.decision.decide
    plan: Callable[[float, tuple[float, ...]], PlanResult]  # (speed, StepInput.road_curvature) -> plan
    abort_path: Callable[[Manoeuvre, TruckNow, float], AbortResult]  # (manoeuvre, truck, time) -> abort path and tries
    origin: int = 0
    target: int = 1
    # the truck's braking capacity on this road (stplan.vehicle.braking.max_decel(mu, payload)); nan:
    # cfg.emergency_decel. The policy never commands more [m/s^2]
    max_decel: float = math.nan
    # (truck, lane index, deceleration) -> PlanResult of world-frame evasion paths from the truck's current
    # state into that lane, roll-checked at its falling speed with that braking (its info's
    # "evasion_candidates", the verdicts on every path tried, go into the evasion_start event); None: no
    # evasion offered
    evade: Callable[[TruckNow, int, float], PlanResult | None] | None = None

    @property
    def capacity(self) -> float:
        """Largest deceleration the policy commands [m/s^2]."""
        cap = self.cfg.emergency_decel
        return min(self.max_decel, cap) if math.isfinite(self.max_decel) else cap

    def lane_y(self, lane: int) -> float:
        """Centre of lane ``lane`` [m] (lanes of equal width, numbered like origin and target)."""
        g = self.geom
        step = g.offset / (self.target - self.origin) if self.target != self.origin else g.lane_width
        return g.y_origin + (lane - self.origin) * step


@dataclass(frozen=True)
class StepResult:
    state: PolicyState
    action: Action
    events: tuple[tuple[str, dict], ...] = ()
    record: dict = field(default_factory=dict)  # per-step values for the time series


def step(state: PolicyState, inp: StepInput, ctx: PolicyContext) -> StepResult:
    """Advance the policy by one step (see the module docstring)."""
    if state.mode in (CHANGING, ABORTING, EVADING):
        res = _manoeuvring(state, inp, ctx)
    elif state.mode == DONE:
        res = _done(state, inp, ctx)
    else:
        res = _guard(_before_change(state, inp, ctx), state, inp, ctx, ctx.origin)
    return _remember_braking(res, inp, ctx)


def _remember_braking(res: StepResult, inp: StepInput, ctx: PolicyContext) -> StepResult:
    """Keep the braking of this step: the last ``brake_lag_s`` of it is in flight for the next steps.

    The policy's own command where it brakes (or drives the roll model); the measured braking
    while the simulator drives (acting at once, so a take-over starts from it without a step).
    """
    a = res.action
    own = a.longitudinal in ("brake", "manoeuvre") or a.braking.decel > 0.0
    d = a.braking.decel if own else measured_braking(inp.obs.accel)
    k = max(int(round(ctx.cfg.brake_lag_s / ctx.dt)), 1)
    hist = (res.state.brake_hist + (d,))[-k:]
    return _with(res, state=_with(res.state, brake_cmd=d, brake_hist=hist))


def _with(obj, **changes):
    """``dataclasses.replace`` for the policy's own frozen dataclasses (state, result, manoeuvre, braking).

    A copy of the instance's dict with ``changes``: the same object as ``replace`` builds, for
    classes without ``__post_init__`` and init-only fields (these have none). ``replace`` goes
    through ``fields()`` and ``__init__`` (about 3 us a call); the policy makes 4-5 a step.
    """
    new = object.__new__(type(obj))
    d = new.__dict__
    d.update(obj.__dict__)
    d.update(changes)
    return new


# --------------------------------------------------------------------------- before the change
def _slower_leader(obs: Observation, ctx: PolicyContext) -> Neighbour | None:
    lead = obs.leader(ctx.origin)
    if lead.present and lead.speed < ctx.v_set - ctx.cfg.slower_margin:
        return lead
    return None


def _decision(inp: StepInput, lead: Neighbour, ctx: PolicyContext):
    """(decision values, change wanted, D_sp) under the configured start reading.

    ``paper``: eq 1-7 at the current gap and speed. ``path``: the paper's start condition anticipated:
    holding its speed, the truck reaches the gap at which that condition (E_steer > 0.5
    *and* gap <= D_sp) first holds, the fixed point ``d = D_sp(d)`` of eq 7 (D_sp falls as
    the gap grows, so there is one; found by bisection on [D_dec, D_safe + D_dec]). The
    change is wanted if the rule fires there, or at the current gap once that is smaller.
    """
    obs, a_l = inp.obs, _finite(lead.accel)
    if ctx.cfg.start == "paper":
        now = ctx.decide(ctx.mu, inp.truck.speed, lead.speed, lead.gap, obs.accel, a_l)
        return now, bool(now.change), float(now.D_sp)
    # the rule is asked for the set speed, the speed the truck would drive unimpeded: equal to
    # its speed while it holds it; once traffic has slowed it, the rule still asks whether
    # the slower leader is worth a change for the speed the truck wants (not whether it is
    # closing in right now, which car following has already stopped)
    v = max(inp.truck.speed, ctx.v_set)
    # the slower vehicle is the slowest one ahead in the lane within the sensing range: a
    # leader that is itself closing in on a slower one comes down to its speed
    v_sur = min(lead.speed, obs.queue_speed(ctx.origin))
    now = ctx.decide(ctx.mu, v, v_sur, lead.gap, obs.accel, a_l)
    lo, hi = _D_DEC, now.D_safe + _D_DEC
    if lead.gap <= lo:
        return now, bool(now.change), float(now.D_sp)
    at = now
    for _ in range(_BISECT):
        mid = 0.5 * (lo + hi)
        at = ctx.decide(ctx.mu, v, v_sur, min(mid, lead.gap), obs.accel, a_l)
        lo, hi = (mid, hi) if at.D_sp > mid else (lo, mid)
    return at, bool(at.change), float(at.D_sp)


def _finite(x: float) -> float:
    return x if math.isfinite(x) else 0.0


def _before_change(state: PolicyState, inp: StepInput, ctx: PolicyContext) -> StepResult:
    lead = _slower_leader(inp.obs, ctx)
    events: list[tuple[str, dict]] = []
    if lead is None:
        if state.decided:
            events.append(("decision_cancelled", {"reason": "no slower leader in the lane"}))
        return StepResult(_with(state, mode=CRUISE, decided=False, postponed=(), leader="", speed_cap=math.inf,
                                  change_speed=math.nan),
                          Action("cruise", ctx.v_set), tuple(events), {"policy_mode": CRUISE})
    v, cfg = inp.truck.speed, ctx.cfg
    if state.leader and lead.id != state.leader:
        if state.decided:
            events.append(("decision_cancelled", {"reason": f"another leader: {lead.id}"}))
        state = _with(state, decided=False, leader="", postponed=(), change_speed=math.nan)
    gap_brake = _braking_point(inp, lead, ctx)
    rec: dict[str, Any] = {"brake_point_gap": gap_brake}
    can_try = state.attempt < cfg.max_attempts and inp.t >= state.retry_at and v >= cfg.min_plan_speed
    if can_try and lead.gap <= _window_top(gap_brake, v, cfg) + _LOOKAHEAD_M:
        want, d_sp, state = _wanted(state, inp, lead, ctx, rec, events)
        if want:
            state = _speed_for_change(state, inp, ctx, events)
            started, reason = _try_start(state, inp, ctx, lead, gap_brake, d_sp, rec, events)
            if started is not None:
                return started
            if reason is not None and reason not in state.postponed:
                state = _with(state, postponed=state.postponed + (reason,))
            if (reason is not None and not reason.startswith("target lane") and _is_slow(lead, ctx)
                    and (not math.isfinite(state.change_speed) or 0.0 < v <= state.change_speed + _MATCHED_MPS)):
                # (first, or again once down at the change speed and still no start: the leader braked on
                # and stopped nearer than it was predicted; a lower speed, or none and an evasion)
                state = _slow_for_change(state, inp, ctx, lead, events)
    # path: the truck holds its speed while a change is wanted (_approach_action); paper: it
    # holds its speed down to the paper's own safety distance (eq 6), as the paper's
    # constant-speed setting has it
    mode = APPROACH if lead.gap > gap_brake else FOLLOW
    rec["policy_mode"] = mode
    hold = mode == APPROACH and cfg.start == "paper" and inp.truck.speed <= state.speed_cap
    action = Action("hold", inp.truck.speed) if hold else _approach_action(state, inp, lead, ctx)
    if action.braking.decel > 0.0:
        rec["braking"] = action.braking.decel
    if math.isfinite(state.speed_cap):
        rec["speed_cap"] = state.speed_cap
    return StepResult(_with(state, mode=mode), action, tuple(events), rec)


def _approach_action(state: PolicyState, inp: StepInput, lead: Neighbour, ctx: PolicyContext) -> Action:
    """Longitudinal action before a change (``path`` reading): hold the speed while a change is wanted.

    Once the decision wants a change past this leader, the truck keeps its speed until it
    reaches the braking point (``rules.braking_point_gap``), then brakes itself at the rate
    that brings it down to the leader's speed at the following gap (``rules.approach_decel``,
    about ``plan_decel``), and hands the truck back to SUMO's car following once it has
    matched the leader's speed. SUMO's drivers brake much earlier: the truck's vType brakes at
    the service deceleration, so its Krauss safe gap behind a 70 km/h leader makes it brake
    from about 108 m at 100 km/h, where the braking point is about 60 m (measured,
    docs/traffic_policy.md#start-where-to-change). SUMO drives when no change is wanted, while
    the truck is no faster than the leader, while the leader brakes harder than ``plan_decel``
    (it may be braking to a stop), when the roll boundary caps the speed, and when more than
    service braking would be needed (then :func:`_guard` brakes the truck itself).
    """
    cfg, v = ctx.cfg, inp.truck.speed
    sumo = Action("cruise", min(ctx.v_set, state.speed_cap))
    if cfg.start != "path" or not state.decided or state.leader != lead.id or v > state.speed_cap:
        return sumo
    if v <= lead.speed + _MATCHED_MPS or leader_braking(lead) > cfg.plan_decel:
        # (a leader braking harder than the braking point assumes may be braking to a stop, which the
        # short-horizon predictions of the hold and of the guard's need do not see: SUMO's car following
        # brakes for it. A hold at 25 m/s behind a leader braking at 2.5 m/s^2 to a stop on mu 0.3 began
        # braking 3 s late, at the capacity, and hit it at 23 km/h)
        return sumo
    d = approach_decel(v, lead, cfg)
    if d < cfg.plan_decel:
        return Action("hold", v)
    if d <= min(cfg.service_decel, ctx.capacity):
        cause = f"approach to {lead.id} at {lead.gap:.1f} m, {lead.speed:.1f} m/s"
        return Action("hold", max(v - d * ctx.dt, 0.0), braking=Braking(d, False, cause, d))
    return sumo  # more than the road or service braking gives: _guard decides


def _speed_for_change(state: PolicyState, inp: StepInput, ctx: PolicyContext, events: list) -> PolicyState:
    """Slow down for the change when the roll boundary allows one only at a lower speed.

    Speed is part of the plan (docs/road.md#speed-as-part-of-the-plan): when no candidate is
    feasible at the truck's speed (a curve, a low-friction road) but one is at a lower speed,
    the simulator drives the truck at that speed (its car following brakes at the service
    deceleration) until a change starts or the slower leader is gone. The plan is asked
    as soon as the decision wants the change, so that the truck slows on its approach rather
    than inside the start window.
    """
    plan = ctx.plan(inp.truck.speed, inp.road_curvature)
    if plan.options or not math.isfinite(plan.slow_to) or plan.slow_to >= min(state.speed_cap, ctx.v_set):
        return state
    events.append(("speed_reduction", {"speed": inp.truck.speed, "to": plan.slow_to, "planned_speed": plan.speed,
                                       "reason": plan.reason, "leader": state.leader}))
    return _with(state, speed_cap=plan.slow_to)


def _slow_for_change(state: PolicyState, inp: StepInput, ctx: PolicyContext, lead: Neighbour, events: list) -> PolicyState:
    """A change past a stopped or slow obstacle at a lower speed, when none clears it at the truck's.

    The speeds below the truck's are tried every 2 m/s down to ``min_plan_speed``: braking at
    the service deceleration (after the lag and the jerk-limited rise) down to ``v_k`` closes the
    gap by ``v (lag + service / (2 jerk)) + (v^2 - v_k^2) / (2 service)`` less the obstacle's
    travel (at its speed); the first ``v_k`` whose plan (``ctx.plan(v_k, road_curvature)``) has a path that clears the obstacle
    from that gap is kept, and the truck brakes down to it (:func:`_guard`). The start itself is
    checked again at every step at the truck's actual speed, with its gap; the truck does not
    wait for the gap a path needs at its original speed. Down at ``v_k`` with no start yet (the
    obstacle braked on and stopped nearer than predicted), the search runs again from there: a
    lower speed, or none (0) and the guard's evasion. (Predicting the obstacle's braking here
    instead gave 0 at once behind a leader braking at 3.4 m/s^2 on a wet arc, took away the
    service braking down to ``v_k``, and left the truck braking at the need alone: it hit the
    leader at 0.7 m/s.)
    """
    cfg, g, v = ctx.cfg, ctx.geom, inp.truck.speed
    svc = min(cfg.service_decel, ctx.capacity)  # (a road that gives less: its capacity)
    vk = v - _SLOW_STEP
    while vk >= cfg.min_plan_speed:
        lag = cfg.brake_lag_s + svc / (2.0 * cfg.brake_jerk)
        t_b = lag + (v - vk) / svc
        gap = lead.gap - v * lag - (v * v - vk * vk) / (2.0 * svc) + max(lead.speed, 0.0) * t_b
        plan = ctx.plan(vk, inp.road_curvature)
        x_front = g.front_to_rear_axle - plan.lead_in
        if any(gap >= clear_gap_needed(o.profile, x_front, vk, replace(lead, gap=gap), g.ego_width, cfg,
                                       margin_s=_clear_margin(lead, ctx)) for o in plan.options):
            events.append(("speed_reduction", {"speed": v, "to": vk, "planned_speed": plan.speed, "leader": lead.id,
                                               "reason": f"stopped or slow vehicle {lead.id} at {lead.gap:.1f} m: "
                                                         f"a change clears it at {vk:.1f} m/s"}))
            return _with(state, change_speed=vk)
        vk -= _SLOW_STEP
    return _with(state, change_speed=0.0)  # none: brake for it (the need decides how hard)


def _window_top(gap_brake: float, v: float, cfg: PolicyConfig) -> float:
    """Largest gap at which a change may start: the braking point plus ``window_extra_s`` of travel.

    The margin lets the truck take a free gap a little before it would have to brake, and
    covers a truck that already follows its leader, whose gap hovers around the braking
    point (both are the following distance then).
    """
    return gap_brake + v * cfg.window_extra_s


def _braking_point(inp: StepInput, lead: Neighbour, ctx: PolicyContext) -> float:
    """Gap at which the truck must brake if it has not started a change.

    ``path``: comfortable braking (rules.braking_point_gap). ``paper``: the paper holds the
    speed down to its own safety distance, eq 6 (maximum decelerations of 8 m/s^2).
    """
    if ctx.cfg.start == "paper":
        return float(ctx.decide(ctx.mu, inp.truck.speed, lead.speed, lead.gap, inp.obs.accel, _finite(lead.accel)).D_safe)
    return braking_point_gap(inp.truck.speed, lead.speed, ctx.cfg)


def _wanted(state: PolicyState, inp: StepInput, lead: Neighbour, ctx: PolicyContext, rec: dict, events: list):
    """(change wanted, start distance D_sp, state): the decision, latched once it fires for this leader."""
    if state.decided and state.leader == lead.id:
        return True, state.d_sp, state
    if ctx.cfg.start == "path" and inp.t < state.next_decision_at and state.leader == lead.id:
        return False, math.nan, state
    dec, want, d_sp = _decision(inp, lead, ctx)
    want = want or _is_slow(lead, ctx)  # a stopped vehicle cannot be followed: a change is always wanted
    rec.update(E_r=dec.E_r, E_ra=dec.E_ra, E_steer=dec.E_steer, D_safe=dec.D_safe, D_sp=d_sp, change=want)
    state = _with(state, leader=lead.id, next_decision_at=inp.t + _DECIDE_EVERY_S)
    if want and not state.decided:
        events.append(("decision", {**_dec_dict(dec), "D_sp_start": d_sp, "gap": lead.gap, "leader": lead.id,
                                    "v_ego": inp.truck.speed, "v_leader": lead.speed, "start_mode": ctx.cfg.start,
                                    "slow_obstacle": _is_slow(lead, ctx)}))
        state = _with(state, decided=True, d_sp=d_sp)
    return want, d_sp, state


def _dec_dict(dec) -> dict:
    return {k: getattr(dec, k) for k in ("E_r", "E_ra", "E_steer", "change", "D_safe", "D_sp")}


def _try_start(state, inp, ctx, lead, gap_brake, d_sp, rec, events) -> tuple[StepResult | None, str | None]:
    """Start a lane change now if the gap is inside the start window and a path passes every check.

    Returns (the step's result if it started, else None; the postponement reason, None if
    the window is not reached yet).
    """
    cfg, v = ctx.cfg, inp.truck.speed
    window_hi = _window_top(gap_brake, v, cfg) if cfg.start == "path" else d_sp
    if lead.gap > window_hi:
        return None, None
    plan = ctx.plan(v, inp.road_curvature)
    choice, reason, details = _choose_path(plan, inp, ctx, lead, d_sp)
    if choice is None:
        reason = reason or plan.reason or "no usable path"
        key = details.pop("key", reason)  # log a postponement once per cause, not once per step
        if key not in state.postponed:
            events.append(("lane_change_postponed", {"reason": reason, "gap": lead.gap, "speed": v, **details}))
        return None, key
    opt, need, verdict, check, rejected = choice
    g = ctx.geom
    dx = inp.truck.x_rear + plan.lead_in
    man = Manoeuvre("lane_change", opt.path.translated(dx, g.y_origin), PathProfile(opt.profile.x + dx, opt.profile.offset),
                    v, g.y_origin, g.y_target, inp.t, inp.truck.x_rear, opt.index)
    events.append(("plan", {**plan.info, "planned_speed": plan.speed, "lead_in": plan.lead_in,
                            "planner_chosen": plan.info.get("chosen"), "chosen": opt.index}))
    events.append(("lane_change_start", {"x": inp.obs.x, "rear_x": inp.truck.x_rear, "y": inp.obs.y, "speed": v,
                                         "gap_leader": lead.gap, "leader": lead.id, "start_gap_needed": need,
                                         "D_sp": d_sp, "brake_point_gap": gap_brake, "start_mode": cfg.start,
                                         "attempt": state.attempt + 1, "candidate": opt.index,
                                         "path": opt.path.summary(), "target_lane": verdict.to_dict(),
                                         **({} if check is None else {"plan_check": check}),
                                         **({"plan_check_rejected": list(rejected)} if rejected else {})}))
    rec.update(policy_mode=CHANGING, start_gap_needed=need)
    new = _with(state, mode=CHANGING, man=man, attempt=state.attempt + 1, aborts=0, postponed=(),
                  conflict_logged=False, speed_cap=math.inf, change_speed=math.nan, braking=False)
    return StepResult(new, Action("manoeuvre", v, start=man), tuple(events), rec), None


def _choose_path(plan: PlanResult, inp: StepInput, ctx: PolicyContext, lead: Neighbour, d_sp: float):
    """The cheapest option that clears the leader from the current gap, if the target lane and the roll model allow it.

    Options are tried cheapest first against the start distance (cheap); the target lane is
    then checked for the first one that passes. Other options enter the lane at about the
    same time, so a lane that refuses it is not tried again with them in the same step. Last,
    the option about to be committed is driven in the roll model (its ``check``, the plan-level
    guarantee; the costliest test, so made only when everything else allows the start); when
    the roll model rejects it, the next option that fits the gap is tried the same way.
    """
    cfg, g, v = ctx.cfg, ctx.geom, inp.truck.speed
    if not plan.options:
        return None, plan.reason, {}
    x_front = g.front_to_rear_axle - plan.lead_in  # the truck's front in the path's frame
    need, start_dist, rejected = math.inf, math.inf, []
    for opt in plan.options:
        need = clear_gap_needed(opt.profile, x_front, v, lead, g.ego_width, cfg, margin_s=_clear_margin(lead, ctx))
        start_dist = max(d_sp, need) if cfg.start == "path" else need
        if lead.gap < start_dist:
            continue
        verdict = _target_lane(opt, plan, inp, ctx, x_front)
        if not verdict.ok:
            return None, f"target lane: {verdict.reason}", \
                {"target_lane": verdict.to_dict(), "key": f"target lane {verdict.conflict_with} {verdict.vehicle}"}
        check = opt.check() if opt.check is not None else None  # the plan-level guarantee (stplan.plancheck)
        if check is None or check["ok"]:
            return (opt, need, verdict, check, tuple(rejected)), "", {}
        rejected.append(check)
    if rejected:
        worst = ", ".join(f"#{c['index']} {c['status']} LTR {c['ltr_max']:.3f}" for c in rejected)
        return None, f"the roll model rejected the options that fit the gap ({worst})", \
            {"start_gap_needed": need, "plan_check": rejected, "key": "plan check"}
    return None, f"gap {lead.gap:.1f} m below the {start_dist:.1f} m the path needs", \
        {"start_gap_needed": need, "key": "start gap"}


def _target_lane(opt: PathOption, plan: PlanResult, inp: StepInput, ctx: PolicyContext, x_front: float):
    """The target lane's verdict for a start on ``opt`` now (a gap another vehicle has announced, or another
    controlled truck has claimed, is not free)."""
    cfg, g, v = ctx.cfg, ctx.geom, inp.truck.speed
    tl, tf = inp.obs.leader(ctx.target, announced=True), inp.obs.follower(ctx.target, announced=True)
    t_in = opt.profile.time_to_offset(x_front, v, g.intrusion_offset)
    t_out = (plan.lead_in + opt.profile.x_end) / max(v, 1e-6) + cfg.after_change_s
    verdict = assess_lane(tl, tf, v, t_in, t_out, cfg.enter, cfg)
    if verdict.ok and inp.claims:
        tr = inp.truck
        mine = start_claim("", ctx.target, inp.t, tr.x_rear, tr.x_front, tr.x_rear + plan.lead_in + opt.profile.x_end, v,
                           g.ego_length, cfg.after_change_s)
        held = first_conflict(mine, inp.claims)
        if held is not None:
            return LaneVerdict(False, f"reserved by {held.owner} (its change into lane {held.lane})", "reservation", held.owner)
    return verdict


# --------------------------------------------------------------------------- during the manoeuvre
def _timing(man: Manoeuvre, truck: TruckNow, ctx: PolicyContext) -> tuple[float, float, float]:
    """(progress of the rear axle [-], time until the footprint is in the goal lane, time until the end + margin)."""
    v = max(man.speed, 1e-6)
    total = max(man.profile.final_offset, 1e-6)
    progress = min(abs(truck.y_rear - man.y_from) / total, 1.0)
    # an abort starts before half the offset: the footprint is still in the origin lane
    t_in = 0.0 if man.kind == "abort" else man.profile.time_to_offset(truck.x_front, v, ctx.geom.intrusion_offset)
    t_out = max(man.x_end - truck.x_rear, 0.0) / v + ctx.cfg.after_change_s
    return progress, t_in, t_out


def _lanes_of(man: Manoeuvre, ctx: PolicyContext) -> tuple[int, int]:
    """(goal lane, lane being left) of a manoeuvre."""
    return (ctx.target, ctx.origin) if man.kind == "lane_change" else (ctx.origin, ctx.target)


def _bounding_leaders(man: Manoeuvre, inp: StepInput, ctx: PolicyContext) -> list[Neighbour]:
    """Leaders the truck must not run into: the goal lane's, and the one of the lane being left
    while the body still overlaps it and would not clear it by the keep margin."""
    goal, left = _lanes_of(man, ctx)
    out = [inp.obs.leader(goal)]
    ld = inp.obs.leader(left)
    if ld.present:
        g, cfg, t = ctx.geom, ctx.cfg, inp.truck
        if man.kind == "lane_change":
            need = clear_gap_needed(man.profile, t.x_front, man.speed, ld, g.ego_width, cfg,
                                    margin_s=cfg.keep_clear_margin_s)
            binding = man.profile.offset_at(t.x_front) < lateral_clearance(g.ego_width, ld, cfg) and ld.gap < need
        else:  # back towards the origin: the target lane is left once the footprint is out of it;
            # a vehicle alongside there is resolved by the abort itself, not by braking
            binding = abs(t.y_rear - g.y_origin) > g.intrusion_offset and ld.gap >= 0.0
        if binding:
            out.append(ld)
    return out


def _manoeuvring(state: PolicyState, inp: StepInput, ctx: PolicyContext) -> StepResult:
    man = state.man
    events: list[tuple[str, dict]] = []
    if inp.truck.x_rear >= man.x_end and (man.kind != "abort" or inp.truck.settled):
        # a lane change (an evasion) ends where its path ends (the roll model then settles in
        # ``done``); an abort hands the truck back to the simulator only once the model has settled
        return _manoeuvre_end(state, inp, ctx)
    if man.kind == "evasion":
        return _evading(state, inp, ctx)
    progress, t_in, t_out = _timing(man, inp.truck, ctx)
    goal, _ = _lanes_of(man, ctx)
    verdict = assess_lane(inp.obs.leader(goal), inp.obs.follower(goal), man.speed, t_in, t_out, ctx.cfg.keep, ctx.cfg)
    rec: dict[str, Any] = {"policy_mode": state.mode, "progress": progress}
    if not verdict.ok and man.kind == "lane_change" and _not_moved_yet(man, inp.truck, ctx):
        return _cancel(state, inp, ctx, verdict)
    if not verdict.ok and not state.conflict_logged:
        aborted = _maybe_abort(state, inp, ctx, verdict, progress, events)
        if aborted is not None:
            return aborted
        state = _with(state, conflict_logged=True)
    br, speed = _manoeuvre_brake(state, _bounding_leaders(man, inp, ctx), ctx)
    state = _with(state, man=_with(man, speed=speed))
    rec["braking"] = br.decel
    return StepResult(state, Action("manoeuvre", speed, braking=br), tuple(events), rec)


def _manoeuvre_brake(state: PolicyState, leaders: list[Neighbour], ctx: PolicyContext,
                     floor: float = 0.0) -> tuple[Braking, float]:
    """(jerk-limited braking for ``leaders``, at least ``floor``, the speed after the step) while the roll model drives."""
    man = state.man
    br = manoeuvre_braking(man.speed, leaders, ctx.cfg, state.brake_hist, ctx.dt, state.brake_cmd, ctx.capacity)
    cmd = smooth_decel(min(max(br.decel, floor), ctx.capacity), state.brake_cmd, ctx.dt, ctx.cfg, ctx.capacity)
    br = _with(br, decel=cmd, emergency=br.emergency or floor > ctx.cfg.service_decel)
    return br, max(man.speed - cmd * ctx.dt, 1.0)


def _evading(state: PolicyState, inp: StepInput, ctx: PolicyContext) -> StepResult:
    """During an evasion: brake on at the deceleration its path was roll-checked with, more only for the goal lane's leader.

    No abort and no gap check: the lane passed the emergency thresholds, and turning back
    would meet the obstacle the evasion avoids.
    """
    man = state.man
    br, speed = _manoeuvre_brake(state, [inp.obs.leader(man.lane)], ctx, floor=man.decel)
    rec = {"policy_mode": EVADING, "braking": br.decel, "progress": _timing(man, inp.truck, ctx)[0]}
    return StepResult(_with(state, man=_with(man, speed=speed)), Action("manoeuvre", speed, braking=br), (), rec)


def _not_moved_yet(man: Manoeuvre, truck: TruckNow, ctx: PolicyContext) -> bool:
    """The truck has not left its lane position yet (its front still within the cancel offset)."""
    return man.profile.offset_at(truck.x_front) < ctx.cfg.cancel_offset_m and abs(truck.y_rear - man.y_from) < ctx.cfg.cancel_offset_m


def _cancel(state: PolicyState, inp: StepInput, ctx: PolicyContext, verdict) -> StepResult:
    """A conflict before the truck has moved sideways: the change is called off, not aborted.

    No manoeuvre is needed to undo it (the truck is still on its lane centre, the roll model
    at rest on the straight run-in), so the simulator drives again at once; the attempt
    counts, an abort does not.
    """
    ev = {"target_lane": verdict.to_dict(), "x": inp.obs.x, "speed": state.man.speed}
    new = _with(state, mode=FOLLOW, man=None, decided=False, postponed=(),
                  retry_at=inp.t + ctx.cfg.retry_after_s)
    return StepResult(new, Action("cruise", ctx.v_set), (("lane_change_cancelled", ev),), {"policy_mode": FOLLOW})


def _maybe_abort(state, inp, ctx, verdict, progress, events) -> StepResult | None:
    """Abort back to the origin lane if every condition holds; else log that the change is completed."""
    man, cfg = state.man, ctx.cfg
    why = ""
    if man.kind != "lane_change":
        why = "already aborting"
    elif verdict.conflict_with == "leader" and _braking_resolves(man, inp, ctx):
        why = "conflict with the target-lane leader: service braking resolves it"
    elif state.aborts >= cfg.max_aborts_per_attempt:
        why = "abort already used in this attempt"
    elif progress >= cfg.abort_before_progress:
        why = f"progress {progress:.2f} past {cfg.abort_before_progress:.2f}"
    back, tried = None, None
    if not why:
        why, back, tried = _abort_checks(state, inp, ctx)
    if back is not None and verdict.conflict_with == "follower":
        why = _abort_too_slow(back, inp, ctx, verdict)
        back = None if why else back
    info = {"progress": progress, "target_lane": verdict.to_dict()}
    # the roll model's verdicts on the abort paths, whenever they were asked for
    tries = {} if tried is None else {"abort_candidates": list(tried)}
    if back is None:
        lane = "target" if man.kind == "lane_change" else "origin"
        events.append(("lane_conflict", {**info, "lane": lane, "action": "continue", "why_not_abort": why, **tries}))
        return None
    g = ctx.geom
    ab = Manoeuvre("abort", back, PathProfile.of(back, inp.truck.y_rear), man.speed, inp.truck.y_rear, g.y_origin,
                   inp.t, inp.truck.x_rear)
    events.append(("lane_change_abort", {**info, "x": inp.obs.x, "speed": man.speed, "path": back.summary(), **tries}))
    new = _with(state, mode=ABORTING, man=ab, aborts=state.aborts + 1, conflict_logged=False)
    return StepResult(new, Action("manoeuvre", man.speed, start=ab), tuple(events),
                      {"policy_mode": ABORTING, "progress": progress})


def _braking_resolves(man: Manoeuvre, inp: StepInput, ctx: PolicyContext) -> bool:
    """A target-lane leader ahead (not alongside) that service braking keeps the truck behind."""
    ld = inp.obs.leader(_lanes_of(man, ctx)[0])
    return ld.gap >= 0.0 and not _braking_for(man.speed, [ld], ctx).emergency


def _braking_for(v: float, leaders: list[Neighbour], ctx: PolicyContext) -> Braking:
    """The braking ``leaders`` need from now, after the lag (``emergency``: more than service braking or the road gives)."""
    return manoeuvre_braking(v, leaders, ctx.cfg, (), ctx.dt, 0.0, ctx.capacity)


def _abort_checks(state, inp, ctx) -> tuple[str, Any, tuple[dict, ...] | None]:
    """(why not, abort path or None, the abort candidates tried or None when none were asked for).

    ``("", path, tried)`` when the origin lane is safe to return to and an abort path is inside the
    roll boundary; the abort service is asked only once the origin lane is found safe.
    """
    cfg, man = ctx.cfg, state.man
    of = inp.obs.follower(ctx.origin)
    v_origin = assess_lane(Neighbour("", math.inf, math.nan, math.nan), of, man.speed, 0.0, 0.0, cfg.keep, cfg)
    if not v_origin.ok:
        return f"origin lane: {v_origin.reason}", None, None
    br = _braking_for(man.speed, [inp.obs.leader(ctx.origin)], ctx)
    if br.emergency:
        return f"returning behind {inp.obs.leader(ctx.origin).id} would need {br.decel:.1f} m/s^2", None, None
    res = ctx.abort_path(man, inp.truck, inp.t)
    if res.path is None:
        return "no abort path inside the roll-stability boundary", None, res.candidates
    return "", res.path, res.candidates


def _abort_too_slow(back, inp: StepInput, ctx: PolicyContext, verdict) -> str:
    """Why an abort would not get the truck out of the follower's way in time ("" if it would).

    The follower needs the truck's footprint out of its lane before it arrives: if the abort
    path takes the footprint back out of the target lane only after the follower's time to
    collision, aborting keeps the truck straddling in front of it for longer than completing
    the change does (seen in a sweep: an abort at 47 % of the offset left the footprint in the
    lane for 2.6 s against a TTC of 1.8 s, and the follower braked at 9 m/s^2).
    """
    g = ctx.geom
    inside = abs(inp.truck.y_rear - g.y_origin) - g.intrusion_offset  # depth of the footprint in the target lane
    if inside <= 0.0:
        return ""
    t_exit = PathProfile.of(back, inp.truck.y_rear).time_to_offset(inp.truck.x_front, inp.truck.speed, inside)
    ttc = verdict.margins.get("follower_ttc_s", math.inf)
    if t_exit < ttc:
        return ""
    return (f"the abort path leaves the target lane in {t_exit:.1f} s, after the follower's "
            f"time to collision {ttc:.1f} s: completing")


def _manoeuvre_end(state: PolicyState, inp: StepInput, ctx: PolicyContext) -> StepResult:
    man = state.man
    ev = {"x": inp.truck.x_rear, "front_x": inp.truck.x_front, "y": inp.truck.y_rear,
          "duration": inp.t - man.t_start, "distance": inp.truck.x_rear - man.x_start, "speed": man.speed}
    if man.kind in ("lane_change", "evasion"):
        new = _with(state, mode=DONE, done_at=inp.t)
        kind = "lane_change_end" if man.kind == "lane_change" else "evasion_end"
        if man.kind == "evasion":
            ev["lane"] = man.lane
        return StepResult(new, Action("manoeuvre", man.speed), ((kind, ev),), {"policy_mode": DONE})
    new = _with(state, mode=FOLLOW, man=None, decided=False, retry_at=inp.t + ctx.cfg.retry_after_s, postponed=())
    return StepResult(new, Action("cruise", ctx.v_set), (("abort_end", ev),), {"policy_mode": FOLLOW})


def _done(state: PolicyState, inp: StepInput, ctx: PolicyContext) -> StepResult:
    """After the change: the roll model drives until it has settled, then the simulator."""
    man = state.man
    lane = man.lane if man is not None and man.lane >= 0 else ctx.target
    if inp.truck.settled:
        return _guard(StepResult(state, Action("cruise", ctx.v_set), (), {"policy_mode": DONE}), state, inp, ctx, lane)
    br, speed = _manoeuvre_brake(state, [inp.obs.leader(lane)], ctx)
    return StepResult(_with(state, man=_with(man, speed=speed)), Action("manoeuvre", speed, braking=br), (),
                      {"policy_mode": DONE, "braking": br.decel})


# --------------------------------------------------------------------------- emergencies
def _is_slow(lead: Neighbour, ctx: PolicyContext) -> bool:
    """A stopped or slow obstacle: an end of queue, a broken-down car, a vehicle crawling far below the
    truck's set speed (at most ``slow_leader_speed``, or ``slow_leader_share`` of the set speed: a
    30 km/h car ahead of a 100 km/h truck closes at 19 m/s, a queue more than a leader)."""
    cfg = ctx.cfg
    return lead.present and lead.speed <= max(cfg.slow_leader_speed, cfg.slow_leader_share * ctx.v_set)


def _clear_margin(lead: Neighbour, ctx: PolicyContext) -> float | None:
    """Time margin of the path's clearance of ``lead``: the keep margin for a stopped or slow obstacle.

    The start margin (2.5 s of closing) covers a moving leader's unpredicted braking; a stopped
    vehicle has no speed to mispredict, and 2.5 s of closing on it at 100 km/h (69 m) made the
    path "need" 157 m where 115 m take the body clear of it with 1 s to spare (issue 24).
    """
    return ctx.cfg.keep_clear_margin_s if _is_slow(lead, ctx) else None


def _guard(res: StepResult, before: PolicyState, inp: StepInput, ctx: PolicyContext, lane: int) -> StepResult:
    """Take the brakes from the simulator where the policy needs more than it does safely.

    The need is the deceleration that keeps the truck behind the leader of ``lane`` after the
    air-brake lag (:func:`~stplan.traffic.braking.needed_decel`). The policy brakes itself
    (action ``brake``) when that is more than service braking (an emergency: up to the road's
    ``ctx.capacity``; the simulator's car following brakes late and hard there), when the
    leader is a stopped or slow obstacle and the need has reached ``brake_onset`` (service
    braking in time instead of late), or when a change past a stopped obstacle waits for a
    lower speed (service braking down to it). Braking alone at the capacity not enough (past a stopped
    or slow obstacle: more than service braking needed): an evasion if one is possible. Once braking, it keeps the brakes until the need is below
    ``release_need`` and its command has released to 0; then the simulator drives again.
    A lane change that starts this step is not overridden (its start already cleared the leader).
    """
    if res.action.start is not None or res.action.longitudinal == "manoeuvre":
        return res
    cfg, state, v = ctx.cfg, res.state, inp.truck.speed
    lead = inp.obs.leader(lane)
    slow = _is_slow(lead, ctx)
    slower = state.change_speed > 0.0 and v > state.change_speed  # (0: no lower speed clears it either)
    svc = min(cfg.service_decel, ctx.capacity)  # (on a road that gives less than service braking, the capacity)
    if not slower and not (before.braking and before.brake_cmd > 0.0):
        # whether the policy brakes at all needs only the need's side of the thresholds _take_keep compares
        # it with (most steps it does not brake, and the side costs a few steps of the search instead of 14)
        against = (svc,) + ((cfg.brake_onset,) if slow else ()) + ((cfg.release_need,) if before.braking else ())
        rough = needed_decel(v, lead, cfg, before.brake_hist, ctx.dt, before.brake_cmd, compared_with=against)
        if not any(_take_keep(rough, slow, slower, before, cfg, svc)):
            return _released(res)
    need = needed_decel(v, lead, cfg, before.brake_hist, ctx.dt, before.brake_cmd)
    take, keep = _take_keep(need, slow, slower, before, cfg, svc)
    if not (take or keep):
        return _released(res)
    # evade when braking cannot avoid the collision; past a stopped or slow obstacle already when
    # avoiding it would take emergency braking: a free lane beside it is the better way out than
    # stopping hard in a live lane (SUMO's own lane change passed such a car in 14 of 14 runs)
    # (and past a stopped one that no planned path clears at any lower speed either: the evasive paths
    # are the shorter way round it; without one the truck would stop behind it in a live lane; a crawling
    # queue can be followed instead)
    stopped = lead.present and lead.speed <= cfg.slow_leader_speed
    if need > ctx.capacity or (slow and need > svc) or (stopped and state.change_speed == 0.0):
        evaded = _try_evade(res, before, inp, ctx, lane, lead, need)
        if evaded is not None:
            return evaded
    target = max(need if need >= cfg.release_need or take else 0.0, res.action.braking.decel, svc if slower else 0.0)
    cmd = smooth_decel(min(target, ctx.capacity), before.brake_cmd, ctx.dt, cfg, ctx.capacity)
    if need > ctx.capacity and time_to_collision(lead.gap, v - lead.speed) < cfg.full_brake_ttc_s:
        # an impact that braking at the capacity cannot avoid, seconds away: full braking at once, as an
        # emergency brake assist does (the comfort ramp would cost 0.7 s of it; the brakes' own lag stays)
        cmd = ctx.capacity
    if not take and cmd <= 0.0 and need < cfg.release_need:
        return _released(res)
    return _brake_result(res, before, inp, ctx, lead, need, cmd)


def _take_keep(need: float, slow: bool, slower: bool, before: PolicyState, cfg: PolicyConfig,
               svc: float) -> tuple[bool, bool]:
    """(take the brakes, keep them) of :func:`_guard` at the need ``need`` (``svc``: the service limit)."""
    take = need > svc or (slow and need >= cfg.brake_onset) or slower
    keep = before.braking and (need >= cfg.release_need or before.brake_cmd > 0.0)
    return take, keep


def _released(res: StepResult) -> StepResult:
    """The step's result with the brakes left to the simulator."""
    return _with(res, state=_with(res.state, braking=False, emergency=False))


def _brake_result(res: StepResult, before: PolicyState, inp: StepInput, ctx: PolicyContext, lead: Neighbour,
                  need: float, cmd: float) -> StepResult:
    """The step's result with the policy braking the truck in its lane at ``cmd``."""
    cfg, v = ctx.cfg, inp.truck.speed
    emergency = need > min(cfg.service_decel, ctx.capacity)
    cause = f"leader {lead.id} at {lead.gap:.1f} m, {lead.speed:.1f} m/s" if lead.present else "change speed"
    events = list(res.events)
    if emergency and not before.emergency:
        events.append(("emergency_braking", {"cause": cause, "needed": need, "commanded": cmd, "capacity": ctx.capacity,
                                             "by": "policy", "speed": v, "leader": lead.id, "gap": lead.gap}))
    rec = {**res.record, "braking": cmd, "braking_needed": need, "brake_capacity": ctx.capacity}
    action = Action("brake", max(v - cmd * ctx.dt, 0.0), braking=Braking(cmd, emergency, cause, need))
    # an emergency is logged once per braking episode (a need that hovers about service braking is one episode)
    state = _with(res.state, braking=True, emergency=emergency or before.emergency)
    return StepResult(state, action, tuple(events), rec)


def _evasion_lanes(inp: StepInput, ctx: PolicyContext, lane: int) -> list[int]:
    """The adjacent lanes of ``lane`` that exist and were observed, the scenario's target lane first."""
    lanes = [x for x in (lane + 1, lane - 1) if inp.obs.observed(x, (ctx.origin, ctx.target))]
    return sorted(lanes, key=lambda x: x != ctx.target)


def _try_evade(res: StepResult, before: PolicyState, inp: StepInput, ctx: PolicyContext, lane: int,
               lead: Neighbour, need: float) -> StepResult | None:
    """Start an evasive change if an adjacent lane is free enough and a roll-checked path clears the obstacle.

    For each adjacent lane (:func:`_evasion_lanes`) the caller's ``ctx.evade`` offers paths
    roll-checked at the truck's falling speed while it brakes at ``evade_decel_share`` of the
    capacity; the first whose front is laterally clear of the obstacle ``evade_clear_margin_s``
    before reaching it (:func:`~stplan.traffic.rules.clear_gap_needed`) and whose lane passes
    the *emergency* thresholds at the speed the truck enters it is driven. Nothing offered:
    None (the truck brakes at the capacity).
    """
    if ctx.evade is None:
        return None
    cfg, t = ctx.cfg, inp.truck
    decel = min(need, cfg.evade_decel_share * ctx.capacity)
    thr = replace(cfg.emergency, follower_decel=min(cfg.emergency.follower_decel, _ROAD_GRIP * ctx.mu * _G))
    for ln in _evasion_lanes(inp, ctx, lane):
        plan = ctx.evade(t, ln, decel)
        for opt in (plan.options if plan is not None else ()):
            prof = PathProfile.of(opt.path, t.y_rear)
            need_gap = clear_gap_needed(prof, t.x_front, t.speed, lead, ctx.geom.ego_width, cfg,
                                        margin_s=cfg.evade_clear_margin_s)
            if need_gap > lead.gap:
                continue
            t_in = prof.time_to_offset(t.x_front, t.speed, ctx.geom.intrusion_offset)
            v_in = max(t.speed - decel * t_in, 0.1)
            t_out = max(prof.x_end - t.x_rear, 0.0) / max(t.speed, 1e-6) + cfg.after_change_s
            verdict = assess_lane(inp.obs.leader(ln), inp.obs.follower(ln), v_in, t_in, t_out, thr, cfg)
            if verdict.ok:
                tried = plan.info.get("evasion_candidates")  # the roll model's verdicts, for the event
                return _evasion_start(res, before, inp, ctx, ln, opt, prof, lead, need, decel, need_gap, verdict, tried)
            break  # the other options enter the lane at about the same time
    return None


def _evasion_start(res, before, inp, ctx, lane, opt, prof, lead, need, decel, need_gap, verdict, tried) -> StepResult:
    t = inp.truck
    man = Manoeuvre("evasion", opt.path, prof, t.speed, t.y_rear, ctx.lane_y(lane), inp.t, t.x_rear, opt.index,
                    decel=decel, lane=lane)
    # exactly the brake demand the path was roll-checked with, from the first step (a ramp from the
    # command before would drive another speed profile than the one the roll model admitted: seen on a
    # curve, LTR 0.904 driven where 0.896 was checked)
    cmd = min(decel, ctx.capacity)
    cause = f"evading {lead.id} at {lead.gap:.1f} m, {lead.speed:.1f} m/s"
    events = list(res.events)
    if not before.emergency:
        events.append(("emergency_braking", {"cause": cause, "needed": need, "commanded": cmd, "capacity": ctx.capacity,
                                             "by": "policy", "speed": t.speed, "leader": lead.id, "gap": lead.gap}))
    events.append(("evasion_start", {"lane": lane, "path": opt.path.summary(), "candidate": opt.index, "speed": t.speed,
                                     "decel": decel, "needed": need, "capacity": ctx.capacity, "obstacle": lead.id,
                                     "gap_obstacle": lead.gap, "gap_needed": need_gap, "lane_gaps": verdict.to_dict(),
                                     **({} if tried is None else {"evasion_candidates": tried})}))
    state = _with(res.state, mode=EVADING, man=man, braking=False, emergency=True)
    action = Action("manoeuvre", max(t.speed - cmd * ctx.dt, 0.0), start=man, braking=Braking(cmd, True, cause, need))
    return StepResult(state, action, tuple(events), {**res.record, "policy_mode": EVADING, "braking": cmd,
                                                     "braking_needed": need, "brake_capacity": ctx.capacity})
