"""Studies: a base scenario, axes over any of its fields, one result per cell.

One module per job, each importing only the ones before it:

* :mod:`.spec`: what a study file says (the pydantic schema); it never imports
  the runner;
* :mod:`.expand`: field paths checked, axes and cells built (:func:`load_study`);
* :mod:`.run`: the cells computed on an executor, cached (:func:`run_study`);
* :mod:`.report`: rows, Markdown, CSV, HDF5 and the figure (:func:`write_outputs`).

The names below are re-exported so that ``from twrctl.analysis.study import
load_study, run_study, write_outputs`` is all a caller needs.
"""
from .expand import IGNORED, Cell, Study, StudyAxis, check_field_path, load_study
from .report import (Row, column_axis, csv_text, markdown, output_paths, plot, render_rows,
                     study_figure, tally, value_units, write_hdf5, write_outputs)
from .run import (StudyRun, cell_states, compute_cell, compute_cells, record_problem,
                  run_study)
from .spec import MAX_AXIS_VALUES, MAX_CELLS, ComputeSpec, StudyFile, linspace_spec

__all__ = ["IGNORED", "MAX_AXIS_VALUES", "MAX_CELLS", "Cell", "ComputeSpec", "Row", "Study",
           "StudyAxis", "StudyFile", "StudyRun", "cell_states", "check_field_path", "column_axis",
           "compute_cell", "compute_cells", "csv_text", "linspace_spec", "load_study",
           "markdown", "output_paths", "plot", "record_problem", "render_rows", "run_study",
           "study_figure", "tally", "value_units", "write_hdf5", "write_outputs"]
