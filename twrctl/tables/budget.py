"""What a table costs on the EV3 brick: its file, and its RAM as the robot program holds it.

ev3dev runs from the SD card, so storage is not the constraint
(:data:`twrctl.io.schema.timing.STORAGE_NOTE`); the program holds the table as nested
Python lists, which :func:`ram_bytes_python` estimates against the brick's
64 MB (:data:`twrctl.io.schema.timing.BRICK_RAM_BYTES`).
"""
from __future__ import annotations

from dataclasses import dataclass

from ..io.schema.timing import BRICK_RAM_BYTES, STORAGE_NOTE
from .catalog import CATALOG
from .formats import encode
from .table import LookupTable

#: the formats whose sizes ``lut`` reports (the text and binary ones a program reads)
SIZED = tuple(f.name for f in CATALOG if f.on_brick)


def ram_bytes_python(table: LookupTable) -> int:
    """Estimated RAM of the table as nested Python lists of floats (the on-robot reader)."""
    n3, n4, g = table.shape
    float_obj, ptr, list_hdr = 24, 8, 56  # CPython 32/64-bit upper bound
    return n3 * n4 * g * (float_obj + ptr) + n3 * n4 * list_hdr + n3 * (list_hdr + n4 * ptr)


@dataclass(frozen=True)
class BrickBudget:
    """A table against the brick: bytes per file format, RAM as Python lists."""

    sizes_by_format_bytes: dict[str, int]
    ram_python_bytes: int
    ram_budget_bytes: int = BRICK_RAM_BYTES
    storage: str = STORAGE_NOTE

    @property
    def ram_pct(self) -> float:
        """The table's RAM as % of the brick's."""
        return 100.0 * self.ram_python_bytes / self.ram_budget_bytes


def brick_budget(table: LookupTable, dtype: str = "float64") -> BrickBudget:
    """The table's size in each of :data:`SIZED` formats, and its RAM on the brick."""
    sizes = {f: len(encode(table, f, dtype)) for f in SIZED}
    return BrickBudget(sizes, ram_bytes_python(table))
