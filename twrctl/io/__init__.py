"""Files in and out, by format: a folder each (``schema``, ``hdf5``, ``export``),
and ``guard``, what every command keeps (messages, checked outputs, atomic
writes, signals, limits). A folder imports only the folders after it in
this list (tests/test_layout.py)."""
