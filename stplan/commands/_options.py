"""Shared click option checks of the stplan subcommands."""
from __future__ import annotations

import math

import click

__all__ = ["in_range"]


def in_range(lo: float, hi: float, lo_open: bool = False):
    """A click callback that rejects values outside [lo, hi] (or (lo, hi] with ``lo_open``), NaN included."""

    def check(ctx, param, value):
        if value is None:
            return value
        ok = math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi
        if not ok:
            raise click.BadParameter(f"must be in {'(' if lo_open else '['}{lo}, {hi}], got {value}", param=param)
        return value

    return check
