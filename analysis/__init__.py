"""Studies on top of the SUMO co-simulation: case studies, batches, tables, figures, reports.

- :mod:`analysis.sweep`       sweep files -> runs with stable ids and seeds
- :mod:`analysis.batch`       runs in local worker processes or on a Dask cluster; resume
- :mod:`analysis.metrics`     per-run metrics from a run folder
- :mod:`analysis.tables`      tidy long / wide tables, density summaries, Markdown
- :mod:`analysis.figures`     paper-style figures 12-15, density curves, LTR distributions
- :mod:`analysis.casestudies` case studies with every planner: the paper's 1-4 (tables 5-8), any scenario set
- :mod:`analysis.exact`       the same metrics on an empty road at exactly a case's conditions (on its curve, too)
- :mod:`analysis.curves`      case conditions on curved roads, the curve-choice table
- :mod:`analysis.report`      report.md and a self-contained report.html
- :mod:`analysis.paper`       the paper's own values

Dependencies point one way: ``analysis -> sumo_bridge -> stplan``. Submodules are imported
on use, so ``import analysis`` stays light.
"""
from __future__ import annotations

__all__ = ["load_sweep", "run_batch", "run_case_studies", "write_report"]


def __getattr__(name):  # lazy re-exports (PEP 562)
    if name == "load_sweep":
        from analysis.sweep import load_sweep

        return load_sweep
    if name == "run_batch":
        from analysis.batch import run_batch

        return run_batch
    if name == "run_case_studies":
        from analysis.casestudies import run_case_studies

        return run_case_studies
    if name == "write_report":
        from analysis.report import write_report

        return write_report
    raise AttributeError(f"module 'analysis' has no attribute {name!r}")
