"""The paper's experiments end to end: the grid of runs, focus, selection, simulation, tables.

``run_study`` trains the grid (:mod:`walkintent.study.grid`) cell by cell, resumable
(:mod:`walkintent.study.runs`), picks the cell for the trial simulations
(:mod:`walkintent.study.selection`) and writes the paper's tables and a report;
``run_cv`` cross-validates one cell leave-one-participant-out.
"""

from walkintent.study.cv import run_cv
from walkintent.study.grid import Cell, cell_config, select_cells, study_grid
from walkintent.study.runner import StudyResult, run_study
from walkintent.study.selection import Candidate, select_best

__all__ = [
    "Candidate",
    "Cell",
    "StudyResult",
    "cell_config",
    "run_cv",
    "run_study",
    "select_best",
    "select_cells",
    "study_grid",
]
