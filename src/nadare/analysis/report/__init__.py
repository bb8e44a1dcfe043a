"""Reports of results directories: report.md (figures linked by relative path) and a
self-contained report.html (figures embedded as base64 PNG, inline CSS, no scripts).

``write_report`` describes one run; ``write_comparison`` sets several runs of variants of
one scenario side by side (gate passing counts, structure forces, runout and kinetic
energy against time, and a table of key numbers). Every input file is optional: what is
missing is left out of the report (or said to be missing), never an error.

One module per job, each importing only those before it:

- ``document``: the ``Doc`` renderer (Markdown and HTML, escaping, number formats); knows
  nothing of nadare runs.
- ``run_data``: reading a results directory, a run's key numbers and its warnings.
- ``run_report``: ``write_report``, the report of one run.
- ``comparison``: ``write_comparison``, the report of several variants, and its figures.
"""

from nadare.analysis.report.comparison import (
    COMPARISON_PICTURE_TIMES,
    flow_pictures,
    write_comparison,
)
from nadare.analysis.report.document import CSS, Doc
from nadare.analysis.report.run_data import (
    COLLISION_LIMIT,
    DENSITY_DRIFT_LIMIT,
    DEPOSITED_KIND,
    RunData,
    deposit_upstream,
    gate_names,
    key_numbers,
    load_run,
    mass_balance,
    pile_line_x,
    report_warnings,
    runout_column,
    structure_names,
)
from nadare.analysis.report.run_report import MAP_FIGURES, MAX_SNAPSHOTS, write_report

__all__ = [
    "COLLISION_LIMIT",
    "COMPARISON_PICTURE_TIMES",
    "CSS",
    "DENSITY_DRIFT_LIMIT",
    "DEPOSITED_KIND",
    "MAP_FIGURES",
    "MAX_SNAPSHOTS",
    "Doc",
    "RunData",
    "deposit_upstream",
    "flow_pictures",
    "gate_names",
    "key_numbers",
    "load_run",
    "mass_balance",
    "pile_line_x",
    "report_warnings",
    "runout_column",
    "structure_names",
    "write_comparison",
    "write_report",
]
