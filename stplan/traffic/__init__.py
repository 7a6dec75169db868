"""The truck's lane-change policy in traffic, free of any traffic simulator.

* :mod:`~stplan.traffic.observation` - typed observations of the neighbours;
* :mod:`~stplan.traffic.prediction` - kinematic prediction, time to collision, path timing;
* :mod:`~stplan.traffic.rules` - start distance, gap acceptance with hysteresis, braking;
* :mod:`~stplan.traffic.braking` - the needed deceleration with the air-brake lag, the jerk limit;
* :mod:`~stplan.traffic.machine` - the state machine that combines them;
* :mod:`~stplan.traffic.reservation` - target-lane claims of controlled trucks and their conflicts;
* :mod:`~stplan.traffic.config` - the settings, recorded in every run.

The SUMO bridge (``sumo_bridge.loop``, one ``sumo_bridge.controller`` per truck) observes, calls :func:`~stplan.traffic.machine.step`
and applies the action; ``docs/traffic_policy.md`` explains the rules and their readings.
"""
from .braking import FULL_BRAKE_DEMAND, brake_demand, leader_braking, measured_braking, min_gap, needed_decel, smooth_decel, stopping_distance
from .config import EMERGENCY, ENTER, KEEP, START_MODES, GapThresholds, PolicyConfig
from .machine import (ABORTING, APPROACH, CHANGING, CRUISE, DONE, EVADING, FOLLOW, MODES, AbortResult, Action, LaneGeometry,
                      Manoeuvre, PathOption, PlanResult, PolicyContext, PolicyState, StepInput, StepResult, TruckNow, step)
from .observation import NONE, Neighbour, Observation
from .prediction import AccelTrend, PathProfile, time_to_collision, travel
from .reservation import HEADWAY_S, Claim, conflicts, first_conflict, start_claim
from .rules import (Braking, LaneVerdict, approach_decel, assess_lane, braking_point_gap, clear_gap_needed, following_gap,
                    manoeuvre_braking)

__all__ = [
    "FULL_BRAKE_DEMAND", "brake_demand", "leader_braking", "measured_braking", "min_gap", "needed_decel", "smooth_decel", "stopping_distance",
    "EMERGENCY", "ENTER", "KEEP", "START_MODES", "GapThresholds", "PolicyConfig",
    "ABORTING", "APPROACH", "CHANGING", "CRUISE", "DONE", "EVADING", "FOLLOW", "MODES", "AbortResult", "Action", "LaneGeometry",
    "Manoeuvre",
    "PathOption", "PlanResult", "PolicyContext", "PolicyState", "StepInput", "StepResult", "TruckNow", "step",
    "NONE", "Neighbour", "Observation", "AccelTrend", "PathProfile", "time_to_collision", "travel",
    "HEADWAY_S", "Claim", "conflicts", "first_conflict", "start_claim",
    "Braking", "LaneVerdict", "approach_decel", "assess_lane", "braking_point_gap", "clear_gap_needed", "following_gap",
    "manoeuvre_braking",
]
