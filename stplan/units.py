"""Unit conversions used at the edges (CLI, scenario files, reports).

Inside the code everything is SI (m, s, rad, kg, N). km/h, t, deg and g appear only
at the boundaries and are converted here, once.
"""
from __future__ import annotations

import math

__all__ = ["G", "KMH", "kmh_to_mps", "mps_to_kmh", "t_to_kg", "kg_to_t", "deg", "rad_to_deg"]

G = 9.80665  # standard gravity [m/s^2]
KMH = 1.0 / 3.6  # one km/h in m/s


def kmh_to_mps(v_kmh):
    """Speed in km/h -> m/s."""
    return v_kmh / 3.6


def mps_to_kmh(v_mps):
    """Speed in m/s -> km/h."""
    return v_mps * 3.6


def t_to_kg(m_t):
    """Mass in tonnes -> kg."""
    return m_t * 1000.0


def kg_to_t(m_kg):
    """Mass in kg -> tonnes."""
    return m_kg / 1000.0


def deg(angle_deg):
    """Angle in degrees -> rad."""
    return angle_deg * math.pi / 180.0


def rad_to_deg(angle_rad):
    """Angle in rad -> degrees."""
    return angle_rad * 180.0 / math.pi
