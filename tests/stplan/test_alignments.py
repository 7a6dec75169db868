"""The shipped highway alignments and a road's whole alignment (stplan.alignments): geometry, no SUMO."""
from __future__ import annotations

import math

import numpy as np
import pytest

from stplan.alignments import ALIGNMENTS, ARC_M, LEAD_STRAIGHT_M, is_straight, road_alignment, total_turn
from stplan.errors import InputError


def test_shipped_alignments_start_straight_and_join_their_segments_continuously():
    assert {"straight", "curve_r800", "curve_r600", "s_curve_r800"} <= set(ALIGNMENTS)
    for name, al in ALIGNMENTS.items():
        if name == "straight":
            assert is_straight(al)
            continue
        s_k, k_k = al.knots()
        assert s_k[1] == LEAD_STRAIGHT_M and k_k[0] == k_k[1] == 0.0
        arcs = [(s_k[2 * i], s_k[2 * i + 1]) for i, seg in enumerate(al.segments) if seg.kind == "arc"]
        start, end = arcs[0]
        assert end - start == ARC_M
        assert al.curvature_at(np.array([0.0, al.length]))[-1] == 0.0  # ends straight
        # curvature continuous: the clothoids join their neighbours
        assert np.all(k_k[1:-1:2] == k_k[2::2])
    assert math.degrees(total_turn(ALIGNMENTS["curve_r800"])) == pytest.approx(53.71, abs=0.01)
    assert total_turn(ALIGNMENTS["s_curve_r800"]) == pytest.approx(0.0, abs=1e-12)
    assert total_turn(ALIGNMENTS["curve_r600_right"]) == pytest.approx(-total_turn(ALIGNMENTS["curve_r600"]))


def test_a_straight_extends_every_alignment_to_the_road_length():
    for name in ALIGNMENTS:
        al = road_alignment(name, 3000.0)
        assert al.length == pytest.approx(3000.0) and al.segments[-1].kind == "straight"
        base = ALIGNMENTS[name].segments
        assert al.segments[:len(base)] == base if base[-1].kind != "straight" else al.segments[:-1] == base[:-1]
    with pytest.raises(InputError, match="longer than road.length_m"):
        road_alignment("s_curve_r800", 2000.0)
    assert road_alignment("s_curve_r800", 2050.0).length == pytest.approx(2050.0)
