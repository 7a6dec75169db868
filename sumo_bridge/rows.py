"""One row of ``timeseries.parquet`` per SUMO step: the truck, the policy, the observation.

The columns are described in :data:`sumo_bridge.summary.TIMESERIES_COLUMNS`.
"""
from __future__ import annotations

import math
from typing import Any

__all__ = ["step_row"]

_DECISION = ("E_r", "E_ra", "E_steer", "D_safe", "D_sp")
_POLICY = ("brake_point_gap", "start_gap_needed", "progress", "braking")
_NAN = math.nan


def step_row(t: float, obs, policy: dict[str, Any], truck: dict[str, Any], measured_accel: dict[str, float],
             lanes: tuple[tuple[str, int], ...]) -> dict[str, Any]:
    """The row of the step that ends at ``t``.

    Parameters
    ----------
    t : float
        SUMO time at the end of the step [s].
    obs : stplan.traffic.Observation
        The observation at its start.
    policy : dict
        The policy's record of the step (``policy_mode`` and the decision's values).
    truck : dict
        The truck's columns (:meth:`sumo_bridge.drive.ModelDrive.columns`).
    measured_accel : dict
        SUMO's acceleration of each neighbour in the step [m/s^2] (the observation has the trend).
    lanes : tuple
        ``(("origin", lane), ("target", lane))``: the lanes whose leader and follower are recorded.
    """
    row: dict[str, Any] = {"time": t, "state": policy.get("policy_mode", "")}
    row.update(truck)
    row["lane"] = obs.lane
    row["obs_x"], row["obs_y"], row["obs_speed"], row["obs_accel"] = obs.x, obs.y, obs.speed, obs.accel
    for key in _DECISION:
        row[key] = policy.get(key, _NAN)
    row["change"] = bool(policy.get("change", False))
    for key in _POLICY:
        row[key] = policy.get(key, _NAN)
    for tag, lane in lanes:
        for role, nb in (("leader", obs.leader(lane)), ("follower", obs.follower(lane))):
            row[f"{tag}_{role}_id"] = nb.id
            row[f"{tag}_{role}_gap"] = nb.gap if nb.present else _NAN
            row[f"{tag}_{role}_speed"] = nb.speed
            row[f"{tag}_{role}_accel"] = measured_accel.get(nb.id, _NAN)
            row[f"{tag}_{role}_accel_trend"] = nb.accel
    row["min_gap"] = obs.min_gap if math.isfinite(obs.min_gap) else _NAN
    row["ttc"] = obs.min_ttc if math.isfinite(obs.min_ttc) else _NAN
    row["ttc_id"], row["ttc_role"] = obs.min_ttc_id, obs.min_ttc_role
    row["drac"] = obs.max_drac
    row["n_neighbours"] = obs.n_vehicles
    return row
