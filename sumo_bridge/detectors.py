"""Road-level traffic of a run: SUMO lane-area detectors (E2) per road segment and lane, ``traffic.parquet``.

The road is one SUMO edge (``sumo_bridge.network``), so SUMO's ``laneData`` gives one value per
lane for the whole road. E2 detectors lie on a lane without changing it: the bridge writes one
``laneAreaDetector`` per lane and segment (``outputs.segment_m`` long, the last segment takes
the rest) with ``period = outputs.traffic_period_s`` into ``detectors.add.xml`` and loads it
with the run's ``--additional-files`` (not the warm-up's: the saved state and its key stay as
they are). SUMO writes ``e2.xml``; after the run it becomes ``traffic.parquet``, one row per
interval, segment and lane, by Edie's generalised definitions over the area of length L and
the interval T (docs/fleet.md#road-level-traffic):

    density  k = sampledSeconds / (L T)                  [veh/km]
    flow     q = meanSpeed * sampledSeconds / (L T)      [veh/h]  (distance driven / (L T))
    speed    v = q / k = meanSpeed                       [km/h]

so q = k v holds exactly. An interval with no vehicle on the area has flow and density 0 and
no speed (NaN; SUMO writes -1). On a curved road a lane is longer or shorter than the road's
reference line; a segment is the same share of every lane's length (``station_from_m`` /
``station_to_m`` are along the reference line).

Written by hand (no library reads SUMO's detector XML into a table); the XML is read with
the standard library's ElementTree.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

__all__ = ["Segment", "segments", "detector_xml", "detector_args", "write_traffic", "read_e2", "TRAFFIC_COLUMNS", "capacity", "traffic_figures", "ADDITIONAL", "E2_FILE",
           "TRAFFIC_FILE"]

ADDITIONAL = "detectors.add.xml"  # the additional file of the run folder
E2_FILE = "e2.xml"  # SUMO's detector output
TRAFFIC_FILE = "traffic.parquet"
_END_CLEARANCE_M = 0.1  # the last area ends this short of the lane's end (SUMO refuses an area past it)

#: columns of traffic.parquet (one row per interval, road segment and lane)
TRAFFIC_COLUMNS = {
    "begin_s": "start of the interval, SUMO time [s]", "end_s": "end of the interval [s]",
    "segment": "road segment, 0 at the road's entry", "station_from_m": "segment start along the road [m]",
    "station_to_m": "segment end along the road [m]", "lane": "lane index (0 = rightmost)",
    "flow_veh_h": "flow q = distance driven on the area / (L T) [veh/h]",
    "speed_kmh": "space-mean speed v = q / k (SUMO's meanSpeed) [km/h]; NaN: no vehicle on the area",
    "density_veh_km": "density k = vehicle-seconds on the area / (L T) [veh/km]",
    "sampled_s": "vehicle-seconds on the area (SUMO's sampledSeconds) [s]",
    "n_entered": "vehicles that entered the area in the interval (SUMO's nVehEntered)",
}


@dataclass(frozen=True)
class Segment:
    """One road segment: its index and stations along the road's reference line [m]."""

    index: int
    station_from_m: float
    station_to_m: float


def segments(road_length_m: float, segment_m: float) -> tuple[Segment, ...]:
    """The road cut into segments of ``segment_m``; the last takes the rest (a rest under half a
    segment joins the one before it, so no segment is a sliver)."""
    if not (road_length_m > 0.0 and segment_m > 0.0):
        raise ValueError(f"road length and segment length must be > 0, got {road_length_m}, {segment_m}")
    n = max(int(math.floor(road_length_m / segment_m)), 1)
    if road_length_m - n * segment_m >= 0.5 * segment_m:
        n += 1
    edges = [min(i * segment_m, road_length_m) for i in range(n)] + [road_length_m]
    return tuple(Segment(i, float(edges[i]), float(edges[i + 1])) for i in range(n))


def _detector_id(seg: int, lane: int) -> str:
    return f"e2_s{seg}_l{lane}"


def _area(seg: Segment, lane_length_m: float, road_length_m: float) -> tuple[float, float]:
    """(pos, endPos) [m] of a segment's area on a lane: the segment's share of the lane, short of its end."""
    scale = float(lane_length_m) / float(road_length_m)
    return seg.station_from_m * scale, min(seg.station_to_m * scale, float(lane_length_m) - _END_CLEARANCE_M)


def detector_xml(edge_id: str, lane_lengths_m, road_length_m: float, segs: tuple[Segment, ...], period_s: float) -> str:
    """The additional file: one ``laneAreaDetector`` per segment and lane, writing :data:`E2_FILE`.

    Lane ``i`` is ``{edge_id}_{i}`` of length ``lane_lengths_m[i]``; a segment covers the same
    share of each lane as of the road.
    """
    lines = ["<additional>"]
    for lane, length in enumerate(lane_lengths_m):
        for seg in segs:
            a, b = _area(seg, length, road_length_m)
            lines.append(f'    <laneAreaDetector id={quoteattr(_detector_id(seg.index, lane))} '
                         f'lane={quoteattr(f"{edge_id}_{lane}")} pos="{a:.3f}" endPos="{b:.3f}" '
                         f'period="{period_s:g}" file="{E2_FILE}"/>')
    lines.append("</additional>")
    return "\n".join(lines) + "\n"


def _num(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else math.nan
    except ValueError:
        return math.nan


def read_e2(path: Path, lane_lengths_m, road_length_m: float, segs: tuple[Segment, ...]):
    """SUMO's E2 output as the table of :data:`TRAFFIC_COLUMNS` (empty: no interval written)."""
    import pandas as pd

    by_id = {_detector_id(s.index, lane): (s, lane) for lane in range(len(lane_lengths_m)) for s in segs}
    rows = []
    if Path(path).is_file() and Path(path).stat().st_size > 0:
        for iv in ET.parse(path).getroot().iter("interval"):
            hit = by_id.get(iv.get("id", ""))
            if hit is None:
                continue
            seg, lane = hit
            begin, end = _num(iv.get("begin")), _num(iv.get("end"))
            a, b = _area(seg, lane_lengths_m[lane], road_length_m)
            area = b - a
            sampled, mean_speed = _num(iv.get("sampledSeconds")), _num(iv.get("meanSpeed"))
            rows.append({"begin_s": begin, "end_s": end, "segment": seg.index, "station_from_m": seg.station_from_m,
                         "station_to_m": seg.station_to_m, "lane": lane, **_edie(sampled, mean_speed, area, end - begin),
                         "sampled_s": sampled, "n_entered": _count(iv.get("nVehEntered"))})
    df = pd.DataFrame(rows, columns=list(TRAFFIC_COLUMNS))
    return df.sort_values(["begin_s", "segment", "lane"], kind="stable").reset_index(drop=True)


def _count(text: str | None) -> int:
    n = _num(text)
    return int(n) if math.isfinite(n) else 0


def _edie(sampled_s: float, mean_speed_mps: float, length_m: float, period_s: float) -> dict[str, float]:
    """Flow [veh/h], speed [km/h] and density [veh/km] of an area of ``length_m`` over ``period_s``."""
    if not (length_m > 0.0 and period_s > 0.0) or not math.isfinite(sampled_s):
        return {"flow_veh_h": math.nan, "speed_kmh": math.nan, "density_veh_km": math.nan}
    k = sampled_s / (length_m * period_s)  # [veh/m]
    if sampled_s <= 0.0 or not (mean_speed_mps >= 0.0):
        return {"flow_veh_h": 0.0, "speed_kmh": math.nan, "density_veh_km": 0.0}
    return {"flow_veh_h": k * mean_speed_mps * 3600.0, "speed_kmh": mean_speed_mps * 3.6, "density_veh_km": k * 1000.0}


CAPACITY_WINDOW = 5  # intervals averaged for the capacity (5 x 60 s = the highest 5-minute flow)


def capacity(traffic, window: int = CAPACITY_WINDOW) -> dict[str, float]:
    """The highest all-lane flow of any segment averaged over ``window`` consecutive full intervals.

    Returns ``capacity_veh_h`` [veh/h] and ``capacity_segment``; NaN and -1 when no segment has
    ``window`` full intervals (a run shorter than 5 minutes of detector intervals). A partial
    last interval (the run ended inside it) does not count.
    """
    none = {"capacity_veh_h": math.nan, "capacity_segment": -1}
    if traffic is None or len(traffic) == 0:
        return none
    per = _full_intervals(traffic).groupby(["segment", "begin_s"], sort=True)["flow_veh_h"].sum()
    best, seg = -math.inf, -1
    for s, series in per.groupby(level=0):
        if len(series) >= window:
            m = float(series.rolling(window).mean().max())
            if m > best:
                best, seg = m, int(s)
    return none if seg < 0 else {"capacity_veh_h": best, "capacity_segment": seg}


def _layout(sc, net) -> tuple[tuple[float, ...], float, tuple[Segment, ...]]:
    """(lane lengths, road length along the reference line, segments) of a run's net."""
    lanes = net.lane_lengths or (net.length,) * net.lanes
    road = net.reference.s_end if net.reference is not None and not net.is_straight else net.length
    return tuple(lanes), float(road), segments(float(road), sc.outputs.segment_m)


def detector_args(sc, net, run_dir: Path) -> list[str]:
    """Write the run's detectors (``outputs.traffic``) and return SUMO's option loading them ([] without)."""
    if not sc.outputs.traffic:
        return []
    from stplan.io import atomic_write_text

    lanes, road, segs = _layout(sc, net)
    path = Path(run_dir) / ADDITIONAL
    atomic_write_text(path, detector_xml(net.edge_id, lanes, road, segs, sc.outputs.traffic_period_s))
    return ["--additional-files", str(path)]


def write_traffic(sc, net, run_dir: Path):
    """After SUMO has closed: ``e2.xml`` -> ``traffic.parquet`` (atomically); the table, or None without detectors."""
    if not sc.outputs.traffic:
        return None
    from stplan.io import atomic_path

    lanes, road, segs = _layout(sc, net)
    df = read_e2(Path(run_dir) / E2_FILE, lanes, road, segs)
    with atomic_path(Path(run_dir) / TRAFFIC_FILE) as tmp:
        df.to_parquet(tmp, index=False)
    return df


def traffic_figures(run_dir: Path, t_depart: float, truck_id: str) -> dict[str, float]:
    """The summary's road-level figures of a run folder: trips, travel time and delay, throughput, capacity.

    Trips are SUMO's tripinfo rows of the vehicles (the truck left out) that departed at or
    after the truck's insertion ``t_depart`` (SUMO time) and arrived before the end; their mean
    ``duration`` and ``timeLoss`` are the travel time and the delay. Throughput is the mean
    all-lane flow of the last segment over the full intervals of ``traffic.parquet``;
    capacity as :func:`capacity`. Keys whose source file is missing are left out.
    """
    import pandas as pd

    out: dict[str, float] = {}
    trip = Path(run_dir) / "tripinfo.parquet"
    if trip.is_file() and trip.stat().st_size > 0:
        t = pd.read_parquet(trip)
        if not {"tripinfo_id", "tripinfo_depart", "tripinfo_arrival"} <= set(t.columns):  # no vehicle at all (SUMO
            t = pd.DataFrame(columns=["tripinfo_id", "tripinfo_depart", "tripinfo_arrival", "tripinfo_duration",
                                      "tripinfo_timeLoss"])  # writes no columns then: a run ended at insertion)
        done = t[(t["tripinfo_id"] != truck_id) & (t["tripinfo_depart"] >= t_depart - 1e-9) & t["tripinfo_arrival"].notna()]
        out.update(trips=int(len(done)),
                   travel_time_mean_s=float(done["tripinfo_duration"].mean()) if len(done) else math.nan,
                   delay_mean_s=float(done["tripinfo_timeLoss"].mean()) if len(done) else math.nan)
    path = Path(run_dir) / TRAFFIC_FILE
    if path.is_file():
        tr = pd.read_parquet(path)
        out["throughput_veh_h"] = _throughput(tr)
        out.update(capacity(tr))
    return out


def _full_intervals(traffic):
    """The rows of the full detector intervals (a partial last one, where the run ended inside it, left out)."""
    length = traffic["end_s"] - traffic["begin_s"]
    return traffic[np.isclose(length, length.max())]


def _throughput(traffic) -> float:
    """Mean all-lane flow [veh/h] of the last segment over the full intervals (NaN: none)."""
    if len(traffic) == 0:
        return math.nan
    full = _full_intervals(traffic)
    full = full[full["segment"] == traffic["segment"].max()]
    return float(full.groupby("begin_s")["flow_veh_h"].sum().mean()) if len(full) else math.nan
