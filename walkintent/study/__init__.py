"""The paper's experiments end to end: the grid of runs, focus, selection, simulation, tables.

``run_study`` trains the grid (:mod:`walkintent.study.grid`) cell by cell, resumable
(:mod:`walkintent.study.runs`), picks the cell for the trial simulations
(:mod:`walkintent.study.selection`) and writes the paper's tables and a report;
``run_cv`` cross-validates one cell leave-one-participant-out.
"""

from walkintent.study.cv import run_cv
from walkintent.study.grid import Cell, beyond_cells, cell_config, select_cells, study_grid
from walkintent.study.results import run_dir_of
from walkintent.study.runner import StudyResult, default_study_dir, run_study
from walkintent.study.selection import Candidate, select_best
from walkintent.study.trials import parse_trial_spec

__all__ = [
    "Candidate",
    "Cell",
    "StudyResult",
    "beyond_cells",
    "cell_config",
    "default_study_dir",
    "parse_trial_spec",
    "run_cv",
    "run_dir_of",
    "run_study",
    "select_best",
    "select_cells",
    "study_grid",
]
