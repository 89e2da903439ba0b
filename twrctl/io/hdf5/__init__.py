"""Every HDF5 file twrctl writes and reads: traces (``trace``, checked by
``tracecheck``), maps (``maps``), regions of attraction (``roa``), studies
(``study``), gain tables (``table``); the shared writing (``common``), which
file a file is (``kind``) and the checked opening (``read``)."""
