"""Starting and closing SUMO safely (libsumo in-process, or traci + sumo-gui).

libsumo is one simulation per process and not thread-safe; calling ``libsumo.start``
while a simulation runs silently replaces it (docs/sumo_notes.md#one-libsumo-per-process). :class:`SumoSession`
therefore refuses to start a second simulation in the same process, always closes in a
``finally``, and turns every SUMO failure into a one-line
:class:`stplan.errors.SimulationError` (with the first error line of SUMO's own log when
there is one). Parallel runs are processes, one libsumo each.

``--gui`` runs the same loop over traci with ``sumo-gui``; libsumo and traci expose the
same ``vehicle`` / ``simulation`` API, so the loop code does not change. :class:`GuiOptions`
sets sumo-gui's delay per step and whether the window closes at the end (``--quit-on-end``,
the default of ``stplan simulate --gui``) or stays open until the user closes it
(``stplan replay --gui``): sumo-gui writes the run's SUMO outputs (tripinfo, SSM log) only
when its simulation is closed, so the session then waits for the window to be closed.

A screenshot (``stplan replay --gui --screenshot F``) is :data:`SCREENSHOT_PX`: sumo-gui
saves its view, the window less its menus, toolbars, message window and status bar, so the
window opens a little larger (:data:`SCREENSHOT_WINDOW_PX`) and :func:`fit_screenshot` cuts
the picture to that size about its centre. Handing the size to ``gui.screenshot(view, file,
width, height)`` instead distorts the picture (SUMO #5455, open: the canvas is resized but
not the visible area; measured: the road drawn 16 px high instead of 25, a blank strip at
the right; docs/sumo_notes.md#sumo-gui-screenshots).
"""
from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stplan.errors import SimulationError

from .network import sumo_binary

__all__ = ["SumoSession", "GuiOptions", "sumo_version", "first_error_line", "fit_screenshot", "GUI_VIEW",
           "SCREENSHOT_PX", "SCREENSHOT_WINDOW_PX"]

_ACTIVE = False  # a libsumo simulation is running in this process
GUI_VIEW = "View #0"  # sumo-gui's main view (traci.gui.DEFAULT_VIEW)
SCREENSHOT_PX = (1200, 600)  # the picture of a screenshot, width x height [px]
#: sumo-gui's window for a screenshot [px]: its view is 10 x 215 px smaller under xvfb-run (186 px when
#: the toolbar fits on one row), so at least SCREENSHOT_PX, and the window fits xvfb-run's default 1280 x 1024 screen
SCREENSHOT_WINDOW_PX = (1230, 855)


@dataclass(frozen=True)
class GuiOptions:
    """How a run is shown in sumo-gui.

    Attributes
    ----------
    delay_ms : float or None
        sumo-gui's delay per simulation step [ms] (``--delay``); None keeps sumo-gui's default.
    keep_open : bool
        Leave sumo-gui open at the end of the run (no ``--quit-on-end``); the session then
        waits until the user closes the window.
    screenshot : Path or None
        Save sumo-gui's view as a picture (PNG by the file name) right after the truck's
        insertion, through SUMO's own ``gui.screenshot`` (written by the next step).
    track_truck : bool
        Let the view follow the truck.
    window_size : (int, int) or None
        sumo-gui's window size [px] (``--window-size``); None keeps sumo-gui's own.
    """

    delay_ms: float | None = None
    keep_open: bool = False
    screenshot: Path | None = None
    track_truck: bool = True
    window_size: tuple[int, int] | None = None

    def sumo_gui_args(self) -> list[str]:
        """sumo-gui options: start at once, the delay, and quit at the end unless kept open."""
        args = ["--start"]
        if self.delay_ms is not None:
            args += ["--delay", f"{self.delay_ms:g}"]
        if self.window_size is not None:
            args += ["--window-size", f"{self.window_size[0]},{self.window_size[1]}"]
        if not self.keep_open:
            args.append("--quit-on-end")
        return args


def sumo_version() -> str:
    """SUMO version string of the installed libsumo (e.g. ``"SUMO 1.28.0"``), or ``""``."""
    try:
        import libsumo

        return str(libsumo.getVersion()[1])
    except Exception:  # noqa: BLE001 - version is informational
        return ""


def fit_screenshot(path: str | Path, size: tuple[int, int] = SCREENSHOT_PX) -> str:
    """Cut sumo-gui's picture at ``path`` to ``size`` about its centre; a warning line if it is smaller ("" if not).

    Parameters
    ----------
    path : path
        The picture sumo-gui wrote (any format Pillow reads and writes; PNG by the file name).
    size : (int, int)
        Width and height [px].

    Returns
    -------
    str
        "" when the picture is ``size`` now; else why not (sumo-gui's view was smaller: a
        screen, a window manager or fonts that leave it less room), the picture then cut to
        what it has.
    """
    from PIL import Image

    path = Path(path)
    with Image.open(path) as img:
        w, h = img.size
        cw, ch = min(w, size[0]), min(h, size[1])
        if (w, h) != (cw, ch):
            left, top = (w - cw) // 2, (h - ch) // 2
            img.crop((left, top, left + cw, top + ch)).save(path)
    if (cw, ch) == tuple(size):
        return ""
    return (f"sumo-gui's view was {w} x {h} px, smaller than the {size[0]} x {size[1]} px picture asked for "
            f"(its window left it less room here): {path} is {cw} x {ch} px")


def first_error_line(log: Path | None) -> str:
    """First ``Error:`` line of a SUMO log file, or ``""``."""
    if log is None or not Path(log).is_file():
        return ""
    for line in Path(log).read_text(errors="replace").splitlines():
        if line.startswith("Error"):
            return line.strip()
    return ""


class SumoSession:
    """Context manager around one SUMO simulation.

    Parameters
    ----------
    args
        SUMO options (without the executable).
    gui
        Use traci + ``sumo-gui`` instead of libsumo: True (close at the end) or
        :class:`GuiOptions`.
    log
        SUMO's ``--log`` file (its error lines go into the SimulationError message).

    Examples
    --------
    >>> with SumoSession(["-n", "hw.net.xml"]) as api:   # doctest: +SKIP
    ...     api.simulationStep()
    """

    def __init__(self, args: list[str], gui: bool | GuiOptions = False, log: Path | None = None):
        self.args = list(args)
        self.gui = bool(gui)
        self.gui_options = gui if isinstance(gui, GuiOptions) else GuiOptions()
        self.log = Path(log) if log else None
        self.api: Any = None

    def __enter__(self):
        global _ACTIVE
        if self.log is not None:
            self.args += ["--log", str(self.log)]
        if self.gui:
            self.api = self._start_gui()
            return self.api
        if _ACTIVE:
            raise SimulationError("a SUMO simulation is already running in this process (libsumo runs one per process)")
        try:
            import libsumo
        except ImportError as exc:
            raise SimulationError(f"SUMO is not installed: cannot import libsumo ({exc})") from None
        binary = sumo_binary("sumo")
        try:
            libsumo.start([binary, *self.args])
        except Exception as exc:  # libsumo raises TraCIException / FatalTraCIError / RuntimeError
            detail = first_error_line(self.log) or " ".join(str(exc).split())
            self._safe_close(libsumo)
            raise SimulationError(f"SUMO did not start: {detail}") from None
        _ACTIVE = True
        self.api = libsumo
        return libsumo

    def _start_gui(self):
        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise SimulationError("--gui needs a display, but DISPLAY is not set (run without --gui, or under X11/xvfb-run)")
        binary = sumo_binary("sumo-gui")
        try:
            import traci

            traci.start([binary, *self.gui_options.sumo_gui_args(), *self.args], numRetries=20, label="stplan")
        except Exception as exc:  # noqa: BLE001 - any failure to start the GUI
            raise SimulationError(f"sumo-gui did not start: {' '.join(str(exc).split()) or type(exc).__name__}") from None
        return traci

    @staticmethod
    def _safe_close(api) -> None:
        try:
            api.close()
        except Exception:  # noqa: BLE001 - closing a half-started simulation may fail
            pass

    def __exit__(self, exc_type, exc, tb):
        global _ACTIVE
        if self.api is not None and self.gui and self.gui_options.keep_open:
            print("sumo-gui stays open: close its window to end the run (SUMO writes its outputs then)",
                  file=sys.stderr, flush=True)
        if self.api is not None:
            self._safe_close(self.api)  # traci waits for sumo-gui to exit
        if not self.gui:
            _ACTIVE = False
        self.api = None
        return False
