"""Every figure twrctl draws, one module per kind (matplotlib, Agg, imported lazily).

* :mod:`.figures`: the shared frame (figure on its own canvas, atomic save in the
  format the suffix names, wrapped titles, legends outside the data);
* :mod:`.traces`: the thesis's 2x3 panel of one or several traces;
* :mod:`.maps`: controllability / observability maps;
* :mod:`.sweep`: the maximum-angle search;
* :mod:`.study`: a study's heat map, lines or bars;
* :mod:`.roa`: a region of attraction;
* :mod:`.runlog`: a robot run log and its replay.

This room imports only :mod:`twrctl.io` and takes plain data (dataclasses, dicts,
arrays); matplotlib is imported when a figure is drawn, not when a module is.
"""
