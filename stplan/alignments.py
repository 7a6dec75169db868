"""The shipped highway alignments, and a road's alignment over its whole length.

An alignment (:class:`stplan.road.Alignment`) is the plan of the road's reference line: its
**left edge** (SUMO's node line; the lanes lie to its right, lane 0 rightmost), which on the
straight road is the x axis. It starts at the road's entry, at (0, 0) heading along +x, and a
straight extends it to ``road.length_m`` (an alignment longer than the road is an error,
:func:`road_alignment`).

The curves are laid out for the truck's default departure (front bumper at 200 m) and a lane
change within the first kilometre: a 250 m lead straight (the truck departs on a straight,
50 m before the curve begins), a 150 m clothoid (A = sqrt(R L) = 346 m at R = 800 m; at
100 km/h the lateral jerk of the transition is v^3 / (R L) = 0.18 m/s^3), then the 600 m arc
from 400 m to 1000 m, which the truck reaches 7 s after its departure at 100 km/h and leaves
after 29 s. The S-curve reverses through one 300 m clothoid (two 150 m halves of the same
parameter, back to back through the inflection point at 1150 m) into a 600 m right arc from
1300 m to 1900 m. ``docs/sumo_notes.md#curved-roads`` lists them with their lane lengths.
The paper's case files (``scenarios/case1.toml`` ...) depart at 300 m, 50 m into the entry
clothoid (curvature 1/2400 m at the front bumper), and on the straight road change lanes with
the truck's rear axle between 409 m and 716 m (front bumper from 417 m): inside the arc, so
``stplan case-studies --set road.alignment=curve_r800`` changes lanes in the curve.

| name | segments (m) | curve |
|---|---|---|
| ``straight`` | straight | none |
| ``curve_r800`` | 250 straight, 150 clothoid, 600 arc R 800 left, 150 clothoid | arc 400-1000 m, turns 53.7 deg left |
| ``curve_r600`` | 250 straight, 150 clothoid, 600 arc R 600 left, 150 clothoid | arc 400-1000 m, turns 71.6 deg left |
| ``curve_r800_right`` | as ``curve_r800``, to the right | arc 400-1000 m, 53.7 deg right |
| ``curve_r600_right`` | as ``curve_r600``, to the right | arc 400-1000 m, 71.6 deg right |
| ``s_curve_r800`` | 250 straight, 150 clothoid, 600 arc R 800 left, 300 clothoid, 600 arc R 800 right, 150 clothoid | arcs 400-1000 m (left) and 1300-1900 m (right), no net turn |

Every one ends on a straight that runs to the road's end. A left curve puts the truck's usual
change (lane 0 to lane 1, to the left) towards the inside of the curve, a right curve towards
the outside.
"""
from __future__ import annotations

from types import MappingProxyType
from typing import Mapping, Sequence

from stplan.errors import InputError
from stplan.road import Alignment, Segment

__all__ = ["ALIGNMENTS", "STRAIGHT", "CUSTOM", "LEAD_STRAIGHT_M", "CLOTHOID_M", "ARC_M", "road_alignment", "is_straight",
           "total_turn"]

STRAIGHT = "straight"
CUSTOM = "custom"  # road.alignment of a road given by its own road.segments
LEAD_STRAIGHT_M = 250.0  # straight from the road's entry to the first clothoid [m]
CLOTHOID_M = 150.0  # transition between a straight and an arc [m]
ARC_M = 600.0  # length of every shipped arc [m]


def _curve(radius: float, direction: str, name: str) -> Alignment:
    return Alignment((Segment("straight", LEAD_STRAIGHT_M), Segment("clothoid", CLOTHOID_M),
                      Segment("arc", ARC_M, radius, direction), Segment("clothoid", CLOTHOID_M)), name=name)


def _s_curve(radius: float, name: str) -> Alignment:
    return Alignment((Segment("straight", LEAD_STRAIGHT_M), Segment("clothoid", CLOTHOID_M),
                      Segment("arc", ARC_M, radius, "left"), Segment("clothoid", 2.0 * CLOTHOID_M),
                      Segment("arc", ARC_M, radius, "right"), Segment("clothoid", CLOTHOID_M)), name=name)


#: name -> alignment (read-only); ``straight`` is one straight segment that the road's length
#: extends like any other alignment.
ALIGNMENTS: Mapping[str, Alignment] = MappingProxyType({
    STRAIGHT: Alignment((Segment("straight", LEAD_STRAIGHT_M),), name=STRAIGHT),
    "curve_r800": _curve(800.0, "left", "curve_r800"),
    "curve_r600": _curve(600.0, "left", "curve_r600"),
    "curve_r800_right": _curve(800.0, "right", "curve_r800_right"),
    "curve_r600_right": _curve(600.0, "right", "curve_r600_right"),
    "s_curve_r800": _s_curve(800.0, "s_curve_r800"),
})


def road_alignment(name: str, length_m: float, segments: Sequence[Segment] = ()) -> Alignment:
    """The alignment of a whole road: the named (or custom) one, extended by a straight.

    Parameters
    ----------
    name : str
        A key of :data:`ALIGNMENTS`, or ``"custom"`` for ``segments``.
    length_m : float
        Length of the road's reference line [m]; the alignment starts at the road's entry and
        a straight extends it to this length.
    segments : sequence of stplan.road.Segment
        The custom alignment (``name == "custom"`` only).

    Returns
    -------
    stplan.road.Alignment
        Its segments run exactly from 0 to ``length_m`` (a final straight is lengthened, or
        one appended); its name is ``name``.

    Raises
    ------
    stplan.errors.InputError
        Unknown name, missing or unexpected segments, or an alignment longer than the road.
    """
    if name == CUSTOM:
        if not segments:
            raise InputError('road.alignment = "custom" needs road.segments (one [[road.segments]] table per segment)')
        base = Alignment(tuple(segments), name=CUSTOM)
    elif name in ALIGNMENTS:
        if segments:
            raise InputError(f'road.segments is used only with road.alignment = "custom", not {name!r}')
        base = ALIGNMENTS[name]
    else:
        raise InputError(f"road.alignment = {name!r} is not one of {', '.join([*ALIGNMENTS, CUSTOM])}")
    rest = float(length_m) - base.length
    if rest < -1e-6:
        what = "the road.segments add up to" if name == CUSTOM else f"road.alignment {name!r} is"
        raise InputError(f"{what} {base.length:g} m, longer than road.length_m = {length_m:g}")
    segs = list(base.segments)
    if rest > 1e-6:
        if segs[-1].kind == "straight":
            segs[-1] = Segment("straight", segs[-1].length_m + rest)
        else:
            segs.append(Segment("straight", rest))
    return Alignment(tuple(segs), name=name)


def is_straight(alignment: Alignment) -> bool:
    """Zero curvature everywhere (straights, and clothoids between straights)."""
    return not alignment.knots()[1].any()


def total_turn(alignment: Alignment) -> float:
    """Heading change from the start to the end [rad] (+ = to the left)."""
    s_k, k_k = alignment.knots()
    return float(sum(0.5 * (k_k[i] + k_k[i + 1]) * (s_k[i + 1] - s_k[i]) for i in range(0, len(s_k), 2)))

