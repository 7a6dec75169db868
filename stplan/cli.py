"""The ``stplan`` command line: one console script, subcommands loaded lazily.

Subcommands live beside the code they drive (``stplan/commands/*.py`` for the planner
core; ``sumo_bridge.cli`` and ``analysis.cli`` for co-simulation and studies). They are
imported only when invoked, so ``stplan decide`` never loads SUMO, torch or dask, and
the rest of the ``stplan`` library keeps no import of ``sumo_bridge``/``analysis``
(dependencies point ``analysis -> sumo_bridge -> stplan``; this front-end reaches them
only inside the loaders of its command table, tests/test_imports.py).

Every user error ends in one line ``error: ...`` on stderr and exit code 2 (bad
input or an environment fault: a read-only or full file system, a folder that is not the
command's output, no display) or 1 (a run failed); set ``STPLAN_DEBUG=1`` to see
tracebacks. Bare ``stplan`` (or a group such as ``stplan vehicle``) prints its help.
"""
from __future__ import annotations

import os
import sys
import warnings
from typing import Callable

import click

from stplan import __version__
from stplan.errors import StplanError

# Each loader imports its command when the command is run (or listed by a test), not at
# start-up: `stplan decide` never loads SUMO, torch or dask. The front-end is the one stplan
# module that reaches the layers above (sumo_bridge, analysis), and only inside these loaders.


def _decide():
    from stplan.commands.decide import cli

    return cli


def _plan():
    from stplan.commands.plan import cli

    return cli


def _cluster():
    from stplan.commands.cluster import cli

    return cli


def _vehicle():
    from stplan.commands.vehicle import cli

    return cli


def _stability():
    from stplan.commands.stability import cli

    return cli


def _simulate():
    from sumo_bridge.cli import simulate

    return simulate


def _replay():
    from sumo_bridge.cli import replay

    return replay


def _scenario():
    from sumo_bridge.cli import scenario

    return scenario


def _case_studies():
    from analysis.cli import case_studies

    return case_studies


def _batch():
    from analysis.cli import batch

    return batch


def _report():
    from analysis.cli import report

    return report


def _demo():
    from analysis.cli import demo

    return demo


# name -> (loader of the click command or group, one-line help for `stplan --help`)
COMMANDS: dict[str, tuple[Callable[[], click.Command], str]] = {
    "decide": (_decide, "Fuzzy lane-change decision (E_r, E_ra, E_steer, D_sp) for one situation."),
    "plan": (_plan, "Plan a lane change: path cluster, stability boundary, cost, chosen path."),
    "cluster": (_cluster, "Build or show the PSO-optimal B-spline path cluster."),
    "vehicle": (_vehicle, "Tractor-semitrailer roll model: rollover threshold, closed-loop lane change."),
    "stability": (_stability, "LTR dataset, Transformer surrogate training and evaluation."),
    "simulate": (_simulate, "Run one scenario in SUMO with the truck's planner and roll model in the loop."),
    "replay": (_replay, "Rerun a finished run from its folder and check its summary; --gui shows it in sumo-gui."),
    "scenario": (_scenario, "Scenario files: the reference of every key (--schema), or one file checked and resolved."),
    "case-studies": (_case_studies, "Run the paper's four case studies with every planner; tables and figures."),
    "batch": (_batch, "Run a scenario sweep (local process pool or Dask) into one tidy table."),
    "report": (_report, "Write report.md and report.html for a results folder."),
    "demo": (_demo, "The main job: case studies + small density sweep + report."),
}


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def list_commands(self, ctx):  # noqa: D401 - click API
        return list(COMMANDS)

    def get_command(self, ctx, name):
        entry = COMMANDS.get(name)
        if entry is None:
            return None
        return entry[0]()

    def format_commands(self, ctx, formatter):
        # list the commands from the table, without importing them
        with formatter.section("Commands"):
            formatter.write_dl([(name, help_) for name, (_, help_) in COMMANDS.items()])


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="stplan")
def app():
    """Roll-stability-aware lane-change planning for tractor-semitrailers."""


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _show_warning(message, category, filename, lineno, file=None, line=None):
    # a warning is one line for the user, like an error
    click.echo(f"warning: {_one_line(message)}", err=True)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``stplan`` console script."""
    debug = os.environ.get("STPLAN_DEBUG") == "1"
    if not debug:
        warnings.showwarning = _show_warning
    try:
        app.main(args=argv, prog_name="stplan", standalone_mode=False)
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.exceptions.NoArgsIsHelpError as exc:  # bare `stplan`, `stplan vehicle`: the help, as --help
        click.echo(exc.ctx.get_help())
        return 0
    except click.exceptions.Abort:  # Ctrl-C inside click (a prompt, a progress bar): the same word as below
        click.echo("error: interrupted", err=True)
        return 130
    except KeyboardInterrupt:
        click.echo("error: interrupted", err=True)
        return 130
    except Exception as exc:
        if debug:
            raise
        code, message = _describe(exc)
        click.echo(f"error: {message}", err=True)
        return code
    return 0


def _describe(exc: Exception) -> tuple[int, str]:
    """Exit code and one-line message of an error that ended a command."""
    if isinstance(exc, click.ClickException):  # usage errors, bad parameters: exit 2
        return exc.exit_code, _one_line(exc.format_message())
    if isinstance(exc, StplanError):
        return exc.exit_code, _one_line(exc)
    if isinstance(exc, OSError):  # the file system or the OS refused (full, read-only, ...): the environment
        from stplan.outdir import describe_os_error

        return 2, _one_line(describe_os_error(exc))
    # last resort: still one line, no traceback
    return 1, f"internal error: {type(exc).__name__}: {_one_line(exc)} (STPLAN_DEBUG=1 shows the traceback)"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
