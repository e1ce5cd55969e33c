"""Experiments: studies, Table 1, fault scenarios and their reports, built on the library.

The library (``interface``, ``config``, ``controller/``, ``world/``, ``tracker``, ``sim``)
never imports this package; the command line (``avs_viz.cli``) does. One concept a module:

- ``studyfile``: the study file's schema, its grid expanded into runs, the rows' key;
- ``rows``: the row store (``runs.jsonl``) and one run in a worker;
- ``engine``: where runs go (this process, local workers, a Dask cluster) and the loop
  that runs a study, resumably; re-running one row;
- ``stats``: means and 95 % intervals per cell, paired differences;
- ``report``, ``plots``: a study's report and its pictures, from the rows alone;
- ``provenance``: which code made a row or a table; ``trace``: per-tick CSV;
- ``table1``: the paper's Table 1 (``assets/studies/table1.toml``) with the paper's numbers;
- ``faults``: the fault scenarios and their report.
"""

from ..config import canonical, resolve
from .engine import StudyResult, need_distributed, rerun, run_study, usable_cores
from .provenance import git_commit, provenance, provenance_text
from .report import output_table, report_from_dir, write_report
from .rows import RUNS_FILE, VOLATILE, RowWriter, read_rows, run_row
from .stats import interval
from .studyfile import STUDY_COPY, Output, Run, Study, load_study, parse_study, run_key
from .trace import TRACE_VECTORS, record_trace, trace_header, trace_row

#: the old name of :func:`avs_viz.config.resolve` for a row's settings
config_from_settings = resolve

__all__ = [
    "RUNS_FILE",
    "STUDY_COPY",
    "TRACE_VECTORS",
    "VOLATILE",
    "Output",
    "RowWriter",
    "Run",
    "Study",
    "StudyResult",
    "canonical",
    "config_from_settings",
    "git_commit",
    "interval",
    "load_study",
    "need_distributed",
    "output_table",
    "parse_study",
    "provenance",
    "provenance_text",
    "read_rows",
    "record_trace",
    "report_from_dir",
    "rerun",
    "resolve",
    "run_key",
    "run_row",
    "run_study",
    "trace_header",
    "trace_row",
    "usable_cores",
    "write_report",
]
