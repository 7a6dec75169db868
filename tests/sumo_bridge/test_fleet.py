"""The draw of the automated trucks and their payloads (docs/fleet.md#which-trucks-are-automated): pure, no SUMO.

Properties with margin: determinism, nested sets across shares, only trucks, the share and the
payload range met by the frequencies over many ids, and the two draws independent.
"""
from __future__ import annotations

import numpy as np
import pytest

from sumo_bridge.demand import BG_TRUCK_TYPE
from sumo_bridge.fleet import automated_trucks, fleet_payload_t, is_automated, unit_draw

IDS = [f"bg{lane}.{k}" for lane in range(3) for k in range(1000)]  # SUMO's flow ids: flow id, a dot, a counter


def test_the_draw_is_a_fixed_function_of_seed_and_id():
    assert unit_draw(7, "bg0.3", "automated") == unit_draw(7, "bg0.3", "automated")
    assert unit_draw(7, "bg0.3", "automated") != unit_draw(8, "bg0.3", "automated")
    assert unit_draw(7, "bg0.3", "automated") != unit_draw(7, "bg0.3", "payload")
    u = np.array([unit_draw(1, v, "automated") for v in IDS])
    assert ((0.0 <= u) & (u < 1.0)).all()
    # uniform: the deciles hold 10 % each within 2.5 points (3000 draws: sd of a decile's share 0.55 points)
    counts = np.histogram(u, bins=10, range=(0, 1))[0] / u.size
    assert np.all(np.abs(counts - 0.1) < 0.025)


def test_a_larger_share_adds_trucks_and_never_swaps_them():
    trucks = [(v, BG_TRUCK_TYPE) for v in IDS]
    sets = {s: set(automated_trucks(trucks, 3, s)) for s in (0.0, 0.1, 0.25, 0.5, 1.0)}
    assert sets[0.0] == set() and sets[1.0] == set(IDS)
    assert sets[0.1] <= sets[0.25] <= sets[0.5] <= sets[1.0]
    for s in (0.1, 0.25, 0.5):
        assert abs(len(sets[s]) / len(IDS) - s) < 0.04  # 3000 trucks: sd of the share under 0.01
    assert not any(is_automated(v, "bg_car", 3, 1.0) for v in IDS[:50])  # cars never
    with pytest.raises(ValueError):
        is_automated("bg0.0", BG_TRUCK_TYPE, 3, 1.5)


def test_payloads_span_their_range_independently_of_the_automation_draw():
    p = np.array([fleet_payload_t(v, 5, 10.0, 40.0) for v in IDS])
    assert p.min() >= 10.0 and p.max() < 40.0 and abs(p.mean() - 25.0) < 1.0
    u = np.array([unit_draw(5, v, "automated") for v in IDS])
    assert abs(np.corrcoef(u, p)[0, 1]) < 0.06  # independent draws (sd of r about 0.018 here)
    assert fleet_payload_t("bg0.1", 5, 20.0, 20.0) == 20.0
    with pytest.raises(ValueError):
        fleet_payload_t("bg0.1", 5, 30.0, 20.0)
