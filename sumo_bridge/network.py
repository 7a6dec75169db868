"""The road: a one-way highway, straight or curved, built by SUMO's own ``netconvert``, cached.

One edge ``hw`` from node A to node B, N lanes of the given width, lane 0 rightmost. Its
reference line (the node line, which netconvert's default ``spreadType="right"`` makes the
road's left edge) is the road's alignment (:mod:`stplan.alignments`) starting at A =
(0, 0) heading along +x; lane i's centre is that line offset by
``-(N - i - 1/2) * width`` (+ = left), so the straight road is exactly the net of before:
B at (length, 0), lane centres at y = -9.375, -5.625, -1.875 m for three 3.75 m lanes.
netconvert runs with ``--precision 4`` because with its default two decimals the lane
centres are stored 5 mm off (docs/sumo_notes.md#road-network).

**Curved roads.** The edge gets ``shape=``: the alignment's line, with vertices only at the
ends of straights and, on clothoids and arcs, uniformly spaced at
``h = min(10 m, sqrt(8 e R_in))`` with a chord error e = 5 mm at the road's inner edge
(R_in = R - road width; h = 5.62 m at R = 800 m and 4.85 m at R = 600 m on three 3.75 m
lanes; SUMO's step costs in proportion to the shape's vertices: 0.33 ms per step with the
0.5 mm of before, 1018 vertices per lane on the S-curve, against 0.21 ms with 260 and 0.15 ms
on the straight road, plain SUMO at 1500 veh/h/lane in fast mode), taken from the integrated alignment (:meth:`stplan.road.Alignment.reference`) by
cubic Hermite interpolation. netconvert offsets the lanes from it; a curved net is built
with ``--offset.disable-normalization`` (netconvert otherwise shifts a road that curves into
negative coordinates so that its bounding box starts at the origin).

**Read back.** :func:`read_network` reads the built net with sumolib, never assuming it:
lane widths and speeds, the node line (:attr:`Network.reference`) and every lane's centre
line (:attr:`Network.centrelines`) as a :class:`stplan.road.RoadReference`: positions
resampled uniformly in arc length (about 0.5 m) on SUMO's polyline, heading and curvature
from a cubic smoothing spline (``scipy.interpolate.make_smoothing_spline``, lam = 30 m^3,
an equivalent kernel of a few metres) through its vertices, which filters the 0.1 mm
rounding of the stored coordinates. :func:`check_network` compares them with the
generator (the alignment's line offset by each lane's lateral offset): every lane centre
must lie on it within 1 cm and span it from entry to end, and its heading and curvature must
be within 5e-4 rad and 1e-5 1/m of the generator's line *as built*: the offset line at the
stations of netconvert's vertices, read back through the same smoothing spline
(:func:`_as_built`). So what the spline does to any line, exact or not, is not taken for
netconvert's error: it rounds a curvature jump (an arc without a clothoid, custom alignments
only) over about 20 m either side, the curvature still 1.4 % of the jump off 20 m away (1.5e-5
1/m at R = 1000 m, 4.6e-5 at 300 m), and pulls the curvature to zero at the road's ends.
The check compared with the exact line before, leaving out 20 m either side of a jump, and
refused every straight running into an arc, even at R = 1000 m, for the rounding at 20 m,
while netconvert's vertices lay within 0.14 mm of the offset lines (its 0.1 mm precision)
at R 1000, 600, 300 and 50 m. What netconvert does not build as asked: a road that begins or
ends in a curve (it cuts the lanes at the node: lane 0 started 5 cm into the road at the start of an
R 300 m arc), refused at load. Measured on the shipped alignments (three 3.75 m lanes):
position within 5.0 mm (the chord error), heading within 1.5e-5 rad and curvature within
5e-6 1/m of the line as built; against the exact line, heading within 3.0e-5 rad, curvature
within 1.1e-5 1/m (at the clothoids' ends; 1e-6 rms), against 1.25e-3 1/m for R = 800 m.
Hand-written because sumolib gives lane polylines only; scipy
provides the splines and the nearest-sample search.

Nets are cached by their parameters (and the netconvert version) in
``$STPLAN_CACHE_DIR/sumo_nets`` (default ``~/.cache/stplan/sumo_nets``); the straight road
keeps the key it always had, a curved one adds its segments. A net is built in a temporary
folder and renamed into place, so parallel batch workers that build the same net at the
same time never see a half-written file. A run never uses the cached file itself:
:func:`place_network` copies it into the results tree (``nets/`` of the run folder, or of a
batch's ``shared/`` folder, one copy per net), so that a results folder can be rerun, moved
or sent to someone without the user's cache.
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stplan.alignments import is_straight
from stplan.errors import InputError, SimulationError
from stplan.road import ROAD_SPACING, Alignment, RoadReference

from .scenario_tables import RoadConfig

__all__ = ["EDGE_ID", "NETS_DIR", "Network", "build_network", "place_network", "read_network", "check_network",
           "cache_dir", "sumo_binary", "CHORD_ERROR_M", "POSITION_TOL_M", "HEADING_TOL_RAD", "CURVATURE_TOL"]

EDGE_ID = "hw"
NETS_DIR = "nets"  # folder of the nets inside a run folder or a batch's shared/ folder
_NET_VERSION = 1  # bump when the generated XML changes
_SHAPE_VERSION = 2  # curved nets: bump when the edge shape's sampling changes
CHORD_ERROR_M = 5e-3  # largest chord error of the curved edge shape at the road's inner edge [m]
_MAX_VERTEX_SPACING = 10.0  # [m]
_SMOOTHING = 30.0  # lam of the read-back smoothing spline [m^3]
POSITION_TOL_M = 0.01  # read-back lane centre vs the generator's offset line [m]
HEADING_TOL_RAD = 5e-4  # [rad]
CURVATURE_TOL = 1e-5  # [1/m]
_CURVATURE_WINDOW = 10.0  # generator curvature range compared with, and the ends left out [m]


def cache_dir() -> Path:
    """Folder for cached nets (``$STPLAN_CACHE_DIR`` or ``~/.cache/stplan``)."""
    root = os.environ.get("STPLAN_CACHE_DIR") or os.path.join(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache", "stplan")
    return Path(root) / "sumo_nets"


def sumo_binary(name: str) -> str:
    """Path of a SUMO executable (``sumo``, ``sumo-gui``, ``netconvert``).

    Looks in the ``eclipse-sumo`` wheel first, then ``$SUMO_HOME/bin``, then ``PATH``.

    Raises
    ------
    SimulationError
        If the executable is not installed.
    """
    candidates = []
    try:
        import sumo  # the eclipse-sumo wheel

        candidates.append(Path(sumo.SUMO_HOME) / "bin" / name)
    except ImportError:
        pass
    if os.environ.get("SUMO_HOME"):
        candidates.append(Path(os.environ["SUMO_HOME"]) / "bin" / name)
    for c in candidates:
        if c.is_file() and os.access(c, os.X_OK):
            return str(c)
    found = shutil.which(name)
    if found:
        return found
    raise SimulationError(f"SUMO is not installed: cannot find the {name!r} executable (pip install eclipse-sumo, or set SUMO_HOME)")


@dataclass(frozen=True)
class Network:
    """A built highway net and the geometry read back from it.

    On the straight road the lateral offsets are world y (the reference line is the x axis);
    on a curved road they are measured from the reference line along its left normal, and
    positions along the road are stations of the lane centre lines (:attr:`centrelines`).
    """

    net_file: Path  # the .net.xml
    edge_id: str
    length: float  # SUMO's edge length, every lane's [m]; on a curve the mean of the lanes' own lengths
    lane_centres_y: tuple[float, ...]  # lateral offset of each lane centre from the reference line, lane 0 first [m]; world y on the straight road
    lane_widths: tuple[float, ...]  # [m]
    speed_limit: float  # [m/s]
    reference: RoadReference | None = None  # the road's reference line (the node line, its left edge), read back
    centrelines: tuple[RoadReference, ...] = ()  # each lane's centre line read back from the net, lane 0 first
    lane_shapes: tuple[tuple[tuple[float, float], ...], ...] = ()  # each lane's polyline as netconvert wrote it [m]
    alignment: Alignment | None = None  # the alignment the net was built from and checked against (build / place)
    lane_lengths: tuple[float, ...] = ()  # SUMO's length of each lane, lane 0 first [m] (): every lane is ``length``

    @property
    def lanes(self) -> int:
        return len(self.lane_centres_y)

    @property
    def is_straight(self) -> bool:
        """The road is straight along +x (also when its read-back lines are unknown)."""
        return self.reference is None or (self.reference.is_straight and all(c.is_straight for c in self.centrelines))

    def lane_bounds(self, lane: int) -> tuple[float, float]:
        """(right, left) boundary lateral offset of a lane [m] (world y on the straight road)."""
        y, w = self.lane_centres_y[lane], self.lane_widths[lane]
        return y - w / 2.0, y + w / 2.0


@functools.lru_cache(maxsize=8)
def _netconvert_version(netconvert: str) -> str:
    try:
        out = subprocess.run([netconvert, "--version"], capture_output=True, text=True, timeout=30)
        return out.stdout.splitlines()[0] if out.stdout else ""
    except (OSError, subprocess.SubprocessError):
        return ""


def _net_key(road: RoadConfig, netconvert: str) -> str:
    version = _netconvert_version(netconvert)
    content = {
        "v": _NET_VERSION,
        "length": road.length_m,
        "lanes": road.lanes,
        "width": road.lane_width_m,
        "speed": round(road.speed_limit_mps, 6),
        "netconvert": version,
    }
    alignment = road.road_alignment()
    if not is_straight(alignment):  # the straight road keeps the key it had before alignments existed
        content["shape"] = _SHAPE_VERSION
        content["segments"] = [[seg.kind, seg.length_m, seg.radius_m if seg.kind == "arc" else None,
                                seg.direction if seg.kind == "arc" else None] for seg in alignment.segments]
    payload = json.dumps(content, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def _shape_stations(alignment: Alignment, road_width: float) -> np.ndarray:
    """Stations of the edge shape's vertices: ends of straights, dense on clothoids and arcs."""
    s_k, k_k = alignment.knots()
    out = [0.0]
    for i in range(0, len(s_k), 2):
        s0, s1 = s_k[i], s_k[i + 1]
        k_max = max(abs(k_k[i]), abs(k_k[i + 1]))
        if k_max == 0.0:
            out.append(s1)
            continue
        r_in = 1.0 / k_max - road_width  # the road's inner edge, on either side of the reference line
        h = min(_MAX_VERTEX_SPACING, math.sqrt(8.0 * CHORD_ERROR_M * r_in))
        n = max(1, math.ceil((s1 - s0) / h))
        out += list(np.linspace(s0, s1, n + 1)[1:])
    return np.array(out)


def _write_plain_xml(folder: Path, road: RoadConfig) -> tuple[Path, Path]:
    nod = folder / "hw.nod.xml"
    edg = folder / "hw.edg.xml"
    alignment = road.road_alignment()
    if is_straight(alignment):  # byte for byte the files of before
        end, shape = f'x="{road.length_m:.4f}" y="0"', ""
    else:
        at = alignment.reference().at(_shape_stations(alignment, road.width_m))
        pts = np.column_stack([at.x, at.y])
        end = f'x="{pts[-1, 0]:.4f}" y="{pts[-1, 1]:.4f}"'
        shape = ' shape="' + " ".join(f"{x:.4f},{y:.4f}" for x, y in pts) + '"'
    nod.write_text(
        '<nodes>\n'
        '  <node id="A" x="0" y="0" type="priority"/>\n'
        f'  <node id="B" {end} type="priority"/>\n'
        '</nodes>\n'
    )
    edg.write_text(
        '<edges>\n'
        f'  <edge id="{EDGE_ID}" from="A" to="B" numLanes="{road.lanes}" speed="{road.speed_limit_mps:.6f}" '
        f'width="{road.lane_width_m:.4f}" priority="10"{shape}/>\n'
        '</edges>\n'
    )
    return nod, edg


def _line_from_shape(shape, name: str) -> RoadReference:
    """A SUMO polyline as a reference line: positions on it uniformly in arc length, heading and
    curvature from a smoothing spline through its vertices (module docstring)."""
    from scipy.interpolate import make_smoothing_spline

    pts = np.asarray(shape, dtype=float)
    pts = pts[np.r_[True, np.hypot(*np.diff(pts, axis=0).T) > 1e-9]]  # no zero-length chords
    chords = np.hypot(*np.diff(pts, axis=0).T)
    if pts.shape[0] < 2:
        raise SimulationError(f"lane {name} has no length")
    if pts.shape[0] == 2:  # a straight lane
        return RoadReference.straight(float(chords[0]), tuple(pts[0]), math.atan2(*(pts[1] - pts[0])[::-1]),
                                      ds=float(chords[0]) / math.ceil(chords[0] / ROAD_SPACING))
    # vertices on long chords (straights) so that the spline has data everywhere
    dense = [pts[:1]]
    for a, b, c in zip(pts[:-1], pts[1:], chords):
        m = max(1, math.ceil(c / _MAX_VERTEX_SPACING))
        dense.append(a + (b - a) * (np.arange(1, m + 1) / m)[:, None])
    pts = np.concatenate(dense)
    t = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    spline = make_smoothing_spline(t, pts, lam=_SMOOTHING)
    n = math.ceil(t[-1] / ROAD_SPACING)
    s = np.linspace(0.0, t[-1], n + 1)
    d1, d2 = spline(s, 1), spline(s, 2)
    heading = np.unwrap(np.arctan2(d1[:, 1], d1[:, 0]))
    curvature = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.hypot(d1[:, 0], d1[:, 1]) ** 3
    return RoadReference(s0=0.0, ds=t[-1] / n, x=np.interp(s, t, pts[:, 0]), y=np.interp(s, t, pts[:, 1]),
                         heading=heading, curvature=curvature, name=name,
                         params={"source": "SUMO lane shape", "smoothing_m3": _SMOOTHING})


def read_network(net_file: Path) -> Network:
    """Read the geometry of a built highway net with sumolib.

    Returns
    -------
    Network
        Lane widths, speed, SUMO's length, the node line and every lane's centre line (as
        :class:`stplan.road.RoadReference`), and each lane's lateral offset from the node line
        at the road's entry (along its left normal; world y on the straight road).
    """
    import sumolib

    net = sumolib.net.readNet(str(net_file))
    edge = net.getEdge(EDGE_ID)
    lanes = edge.getLanes()
    reference = _line_from_shape(edge.getRawShape(), EDGE_ID)
    normal = np.array([-math.sin(reference.heading[0]), math.cos(reference.heading[0])])
    origin = np.array([reference.x[0], reference.y[0]])
    offsets = [float(np.round((np.asarray(lane.getShape()[0]) - origin) @ normal, 9)) for lane in lanes]
    return Network(
        net_file=Path(net_file),
        edge_id=EDGE_ID,
        length=float(lanes[0].getLength()),
        lane_centres_y=tuple(offsets),
        lane_widths=tuple(float(lane.getWidth()) for lane in lanes),
        speed_limit=float(lanes[0].getSpeed()),
        reference=reference,
        centrelines=tuple(_line_from_shape(lane.getShape(), lane.getID()) for lane in lanes),
        lane_shapes=tuple(tuple((float(x), float(y)) for x, y in lane.getShape()) for lane in lanes),
        lane_lengths=tuple(float(lane.getLength()) for lane in lanes),
    )


def build_network(road: RoadConfig, cache: Path | None = None) -> Network:
    """Build (or fetch from the cache) the highway net of ``road``.

    Parameters
    ----------
    road
        Road configuration.
    cache
        Cache folder; default :func:`cache_dir`.

    Returns
    -------
    Network
        The net file and the lane geometry read back from it, checked against the road's
        alignment (:func:`check_network`).

    Raises
    ------
    SimulationError
        netconvert is missing or fails, or the net's lanes are not where the alignment puts them.
    """
    netconvert = sumo_binary("netconvert")
    cache = Path(cache) if cache is not None else cache_dir()
    key = _net_key(road, netconvert)
    target = cache / f"highway_{key}"
    net_file = target / "hw.net.xml"
    if net_file.is_file():
        return check_network(read_network(net_file), road)
    cache.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".highway_{key}.", dir=cache))
    try:
        nod, edg = _write_plain_xml(tmp, road)
        cmd = [netconvert, "-n", str(nod), "-e", str(edg), "-o", str(tmp / "hw.net.xml"),
               "--no-turnarounds", "true", "--precision", "4", "--no-warnings", "true"]
        if not is_straight(road.road_alignment()):
            # netconvert otherwise moves a road that curves below y = 0 or x = 0 back to the origin
            cmd += ["--offset.disable-normalization", "true"]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if proc.returncode != 0 or not (tmp / "hw.net.xml").is_file():
            msg = " ".join((proc.stderr or proc.stdout or "").split())[:300]
            raise SimulationError(f"netconvert failed (exit {proc.returncode}): {msg}")
        (tmp / "params.json").write_text(json.dumps({"road": dataclasses.asdict(road), "netconvert": netconvert}, indent=1))
        try:
            os.replace(tmp, target)
        except OSError:
            # another process won the race: its net is identical
            if not net_file.is_file():
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return check_network(read_network(net_file), road)


def _without_paths(data: bytes) -> bytes:
    """A cached net's text with the file names in netconvert's header comment cut to their base names
    (they point into the cache folder it was built in)."""
    text = data.decode("utf-8")
    head, sep, rest = text.partition("-->")
    if not sep:
        return data
    head = re.sub(r'value="[^"]*/([^"/]+)"', r'value="\1"', head)
    return (head + sep + rest).encode("utf-8")


def place_network(road: RoadConfig, root: Path, source: Path | None = None) -> Network:
    """The net of ``road`` as a file inside the results tree: ``root/nets/<name>.net.xml``.

    Parameters
    ----------
    road
        Road configuration (built with :func:`build_network`, from the cache, unless
        ``source`` is given).
    root
        The run folder, or a batch's ``shared/`` folder (one copy per net for all its runs).
    source
        A net file to use instead (a finished run's copy, for a replay); it keeps its name.

    Returns
    -------
    Network
        Pointing at the copy.
    """
    src = Path(source) if source is not None else build_network(road).net_file
    name = src.name if source is not None else f"{src.parent.name}.net.xml"
    dest = Path(root) / NETS_DIR / name
    data = src.read_bytes() if source is not None else _without_paths(src.read_bytes())
    if not dest.is_file() or dest.read_bytes() != data:
        from stplan.io import atomic_write_bytes

        atomic_write_bytes(dest, data)
    net = read_network(dest)
    length = net.reference.s_end if net.reference is not None else net.length
    if net.lanes != road.lanes or abs(length - road.length_m) > 0.5:
        raise InputError(f"{src}: the net has {net.lanes} lanes of {length:.1f} m, the scenario's road "
                              f"{road.lanes} lanes of {road.length_m:.1f} m")
    return check_network(net, road)


def _as_built(shape, generator: RoadReference, offset: float, name: str) -> RoadReference:
    """The lane as it should read back: the alignment's line offset by ``offset`` at the stations of
    netconvert's vertices, through the same smoothing spline as the lane itself (:func:`_line_from_shape`)."""
    pts = np.asarray(shape, dtype=float)
    s, _ = generator.to_frenet(pts[:, 0], pts[:, 1])
    at = generator.at(np.clip(s, 0.0, generator.s_end))
    exact = np.column_stack([at.x - offset * np.sin(at.heading), at.y + offset * np.cos(at.heading)])
    return _line_from_shape(exact, name)


def _lane_mismatch(line: RoadReference, shape, generator: RoadReference, offset: float) -> str:
    """Why a read-back lane centre is not the generator's line offset by ``offset``; "" if it is.

    Positions: SUMO's polyline (``line``'s samples on it) against the offset line. Heading and
    curvature: ``line`` against :func:`_as_built`, the offset line read back the same way, so
    that what the smoothing spline does to the exact line (it rounds a curvature jump over
    about 20 m either side, the curvature overshooting by about 1.4 % of the jump 20 m away)
    is not taken for netconvert's error.
    """
    s, d = generator.to_frenet(line.x, line.y)
    worst = int(np.argmax(np.abs(d - offset)))
    if abs(d[worst] - offset) > POSITION_TOL_M:
        return f"lies {abs(d[worst] - offset):.3f} m off the alignment's line offset by {offset:g} m at station {s[worst]:.1f} m"
    short = [k for k, gap in ((0, abs(s[0])), (-1, abs(s[-1] - generator.s_end))) if gap > POSITION_TOL_M]
    if short:
        why = ("; netconvert cuts the lanes at a node where the road curves: begin and end the road with a straight or a clothoid"
               if any(generator.curvature[k] != 0.0 for k in short) else "")
        return f"does not span the alignment: it runs from station {s[0]:.3f} to {s[-1]:.3f} m of {generator.s_end:.3f} m{why}"
    built = _as_built(shape, generator, offset, line.name)
    dtheta = np.abs(line.heading - np.interp(line.s, built.s, built.heading))
    if dtheta.max() > HEADING_TOL_RAD:
        return f"heads {dtheta.max():.2e} rad off the alignment at station {s[np.argmax(dtheta)]:.1f} m"
    dk = np.abs(line.curvature - np.interp(line.s, built.s, built.curvature))
    if dk.max() > CURVATURE_TOL:
        return f"has a curvature {dk.max():.2e} 1/m off the alignment's at station {s[np.argmax(dk)]:.1f} m"
    return ""


def check_network(net: Network, road: RoadConfig) -> Network:
    """Check a read-back net against the road it was built from; return it with its alignment.

    Every lane's centre line must lie on the road's alignment offset by the lane's lateral
    offset (``-(N - i - 1/2) * width``) within :data:`POSITION_TOL_M`, span it from entry to
    end, and follow its heading within :data:`HEADING_TOL_RAD` and its curvature within
    :data:`CURVATURE_TOL` (module docstring).

    Raises
    ------
    SimulationError
        One line naming the lane and what is off.
    """
    alignment = road.road_alignment()
    generator = alignment.reference()
    n, w = road.lanes, road.lane_width_m
    if net.lanes != n:
        raise SimulationError(f"{net.net_file}: the net has {net.lanes} lanes, the road {n}")
    for i, line in enumerate(net.centrelines):
        offset = -(n - i - 0.5) * w
        if abs(net.lane_centres_y[i] - offset) > POSITION_TOL_M:
            raise SimulationError(f"{net.net_file}: lane {i} starts {net.lane_centres_y[i]:g} m from the road's reference "
                                  f"line, the road puts it at {offset:g} m")
        why = _lane_mismatch(line, net.lane_shapes[i], generator, offset)
        if why:
            raise SimulationError(f"{net.net_file}: lane {i} {why} (alignment {alignment.name!r})")
    return dataclasses.replace(net, alignment=alignment)
