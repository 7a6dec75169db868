"""Embedded tractor-semitrailer yaw-roll model (replaces TruckSim): parameters, tyres, dynamics,
preview driver, batched and single-vehicle simulation, physics stability boundary.

The model is documented in ``docs/roll_model.md`` (equations per sub-model, parameters and
their sources, numerics, validation, driver). Public API (``docs/architecture.md``):

* :func:`make_params`, :func:`params_hash`, :class:`VehicleParams`;
* :data:`MODEL_HASH` (``stplan.vehicle.modelhash``: the hash of the model family);
* :class:`DriverConfig` (:data:`DEFAULT_DRIVER`: LQ optimal preview on the model's own
  linearisation, steering lag 0.15 s; single-point preview available);
* :func:`simulate_lane_changes` -> :class:`BatchResult`; :func:`simulate_open_loop`;
* :class:`TruckModel` / :class:`TruckState` for the SUMO loop;
* :class:`PhysicsBoundary` (``stplan.vehicle.boundary``);
* :func:`static_rollover_threshold`;
* :func:`linearise` -> :class:`LinearModel` (modes, roll mode, RA and LTR per g against
  frequency: ``stplan vehicle frf``).
"""
from __future__ import annotations

from stplan.vehicle.boundary import PhysicsBoundary
from stplan.vehicle.driver import DEFAULT_DRIVER, DriverConfig, gain_table, steady_gain
from stplan.vehicle.params import (
    AXLE_NAMES,
    DEFAULT_BRAKES,
    DEFAULT_PAYLOAD_DENSITY,
    BrakeConfig,
    brake_config,
    MODEL_VERSION,
    Geometry,
    VehicleParams,
    make_params,
    params_hash,
    payload_cg_range,
)
from stplan.vehicle.modelhash import MODEL_HASH
from stplan.vehicle.simulate import (
    DT,
    lead_in,
    BatchResult,
    TruckModel,
    TruckState,
    simulate_lane_changes,
    simulate_open_loop,
)
from stplan.vehicle.linear import LinearModel, linearise
from stplan.vehicle.srt import static_rollover_threshold

__all__ = [
    "AXLE_NAMES",
    "BrakeConfig",
    "DEFAULT_BRAKES",
    "brake_config",
    "MODEL_HASH",
    "MODEL_VERSION",
    "DT",
    "Geometry",
    "VehicleParams",
    "make_params",
    "params_hash",
    "DriverConfig",
    "DEFAULT_DRIVER",
    "gain_table",
    "steady_gain",
    "BatchResult",
    "simulate_lane_changes",
    "simulate_open_loop",
    "lead_in",
    "TruckModel",
    "TruckState",
    "PhysicsBoundary",
    "static_rollover_threshold",
    "LinearModel",
    "linearise",
    "DEFAULT_PAYLOAD_DENSITY",
    "payload_cg_range",
]

