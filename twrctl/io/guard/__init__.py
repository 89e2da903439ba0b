"""What every command keeps: one-line messages and field paths (``messages``),
outputs checked before any work (``targets``), atomic writes (``atomic``),
signals (``interrupts``), resource limits (``limits``)."""
