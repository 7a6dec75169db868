"""The paper's own numbers (section 6: table 4 conditions, tables 5-8 results).

Transcribed from the paper's section 6 (table 4, tables 5-8). The paper ran MATLAB + TruckSim with
TruckSim's own tracking controller; our numbers come from the embedded roll model and
one fixed path-following driver, so they are shown beside the paper's, not fitted to them.

Units as printed in the paper: curvature 1/m, LTR -, steering angle deg (steering-wheel
angle; the paper does not say so, TruckSim's "steering angle" output is the hand-wheel
angle: docs/paper_readings.md#r10-table-metrics), yaw rate deg/s, lateral acceleration g.
"""
from __future__ import annotations

__all__ = ["CASES", "METRICS", "COMPANIONS", "PAPER_TABLES", "metric_rows", "reference_columns", "paper_steering_reduction_pct",
           "CURVED_CURVATURE_LABEL"]

# table 4: case -> (mu, payload [t], speed [km/h], figure)
CASES: dict[int, dict] = {
    1: {"mu": 0.6, "payload_t": 40.0, "speed_kmh": 100.0, "figure": 12, "table": 5},
    2: {"mu": 0.9, "payload_t": 40.0, "speed_kmh": 100.0, "figure": 13, "table": 6},
    3: {"mu": 0.9, "payload_t": 40.0, "speed_kmh": 70.0, "figure": 14, "table": 7},
    4: {"mu": 0.6, "payload_t": 0.0, "speed_kmh": 100.0, "figure": 15, "table": 8},
}

# summary key -> row label of tables 5-8 (with our units). Two of the paper's rows can be read
# two ways, so each gets a companion row right below it (issue 12):
# - curvature: our row is the x-average (1/x_length) integral |kappa| dx; the companion is the
#   average over the B-spline parameter u, the PSO fitness term (eq 16); 1.1-1.2 times larger
#   on the same path;
# - LTR: our row is the largest of tractor, trailer and whole vehicle, the figure the 0.9
#   boundary keeps; the companion is the whole vehicle's, the natural reading of eq 17. The
#   paper's value is shown beside both.
METRICS: dict[str, str] = {
    "avg_curvature": "Average curvature of the path, x-average [1/m]",
    "ltr_max": "Maximum of LTR, largest of tractor / trailer / whole vehicle [-]",
    "avg_steer_deg": "Average steering angle [deg]",
    "avg_yaw_rate_deg_s": "Average yaw rate [deg/s]",
    "avg_lat_acc_g": "Average lateral acceleration [g]",
}

# companion rows: paper metric -> (summary key, row label)
COMPANIONS: dict[str, tuple[str, str]] = {
    "avg_curvature": ("avg_curvature_u", "Average curvature of the path, B-spline u-average (PSO fitness) [1/m]"),
    "ltr_max": ("ltr_total_max", "Whole-vehicle maximum of LTR (eq 17) [-]"),
}


# on a curve the path's average curvature is the world curve's, road and manoeuvre together
# (docs/road.md#what-along-s-means); the u-average stays the B-spline's own (the manoeuvre)
CURVED_CURVATURE_LABEL = "Average curvature of the path, station average of the world curve (road + manoeuvre) [1/m]"


def metric_rows(extra: dict[str, str] | None = None, curved: bool = False) -> list[tuple[str, str, str | None]]:
    """Rows of a table 5-8: ``(summary key, label, key of the paper's value or None)``, companions after their row.

    ``curved``: the table of a curved road (the average curvature is labelled as the world curve's).
    """
    rows = []
    for key, label in METRICS.items():
        rows.append((key, CURVED_CURVATURE_LABEL if curved and key == "avg_curvature" else label, key))
        if key in COMPANIONS:
            ckey, clabel = COMPANIONS[key]
            rows.append((ckey, clabel, key if key == "ltr_max" else None))
    rows.extend((k, v, None) for k, v in (extra or {}).items())
    return rows


def reference_columns(curved: bool = False) -> tuple[str, str]:
    """Names of the two columns with the paper's values (ours, Sigmoid).

    On a curved road they say what they are: the paper's values for the straight road
    (TruckSim), a reference, not the same experiment.
    """
    if curved:
        return "paper, straight road (TruckSim): ours", "paper, straight road (TruckSim): Sigmoid"
    return "paper: ours", "paper: Sigmoid"


# tables 5-8: case -> metric -> (our method, Sigmoid method)
PAPER_TABLES: dict[int, dict[str, tuple[float, float]]] = {
    1: {
        "avg_curvature": (0.00179, 0.01775),
        "ltr_max": (0.73249, 1.0),
        "avg_steer_deg": (9.76623, 12.39901),
        "avg_yaw_rate_deg_s": (1.09961, 1.60889),
        "avg_lat_acc_g": (0.04277, 0.05407),
    },
    2: {
        "avg_curvature": (0.00175, 0.00402),
        "ltr_max": (0.74934, 1.0),
        "avg_steer_deg": (7.70237, 9.05435),
        "avg_yaw_rate_deg_s": (0.62028, 0.88300),
        "avg_lat_acc_g": (0.02438, 0.03051),
    },
    3: {
        "avg_curvature": (0.00351, 0.00801),
        "ltr_max": (0.63285, 0.98316),
        "avg_steer_deg": (10.26115, 12.53339),
        "avg_yaw_rate_deg_s": (0.88337, 1.20238),
        "avg_lat_acc_g": (0.02678, 0.03348),
    },
    4: {
        "avg_curvature": (0.00175, 0.00395),
        "ltr_max": (0.83893, 1.0),
        "avg_steer_deg": (7.01638, 16.21332),
        "avg_yaw_rate_deg_s": (1.14704, 2.80779),
        "avg_lat_acc_g": (0.04652, 0.08669),
    },
}


def paper_steering_reduction_pct(case: int) -> float:
    """The paper's reduction of the average steering angle, ours vs Sigmoid [%].

    21.2, 14.9, 18.1 and 56.7 % for cases 1-4: the "15-25 %" of the text holds for cases
    1-3; case 4 (unloaded) is far outside it.
    """
    ours, sigmoid = PAPER_TABLES[case]["avg_steer_deg"]
    return 100.0 * (sigmoid - ours) / sigmoid
