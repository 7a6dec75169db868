"""Errors that the command line turns into one-line messages.

Every error a user can cause (bad arguments, bad scenario files, corrupted artefacts,
a missing SUMO) is raised as a :class:`StplanError` subclass. ``stplan.cli.main``
prints ``error: <message>`` on one line and exits with the error's ``exit_code``;
no traceback is shown unless ``STPLAN_DEBUG=1`` is set.
"""
from __future__ import annotations

__all__ = ["StplanError", "InputError", "ArtefactError", "SimulationError"]


class StplanError(Exception):
    """Base class of the errors reported to the user on one line."""

    exit_code = 1


class InputError(StplanError, ValueError):
    """Bad user input: an argument, a scenario or sweep file, a value out of range."""

    exit_code = 2


class ArtefactError(StplanError):
    """A shipped or user-supplied artefact (path cluster, surrogate) is missing, corrupted or foreign."""

    exit_code = 2


class SimulationError(StplanError):
    """A simulation failed (SUMO error, diverged vehicle model, ...)."""

    exit_code = 1
