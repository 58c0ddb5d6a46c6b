"""Batch runs ("sweeps") of the simulator: plant-parameter variations and controller grids.

One job per module:

- :mod:`.spec`: the sweep file (TOML): parse, check, expand into runs with stable ids;
- :mod:`.worker`: one run where it executes (library loaded once per worker), its row;
- :mod:`.engines`: serial, local processes, or a Dask cluster;
- :mod:`.store`: ``results.jsonl`` (durable, one line per run: resumable) and ``results.csv``;
- :mod:`.plots`: the PNG figures;
- :mod:`.progress`: the progress bar;
- :mod:`.runner`: a whole sweep (:func:`run_sweep`) and one row again (:func:`rerun`).

The command line is ``python -m birthsim.sweep`` (:mod:`birthsim.sweep`).
"""
from .runner import Report, find_row, rerun, run_sweep
from .spec import Spec, SweepError, expand, load, parse

__all__ = ["run_sweep", "rerun", "find_row", "Report", "Spec", "SweepError", "load", "parse", "expand"]
