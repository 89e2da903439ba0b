"""Gain tables on disk: one registry of formats (name, suffixes, writer, reader).

:data:`REGISTRY` holds every format of the one list of them
(:data:`twrctl.tables.catalog.CATALOG`: its name and file suffixes): how to write
it and (all but ``mat``) how to read it back and how to recognise its content.
``write(path, table, fmt)`` (``fmt`` from the suffix when omitted) and
``read(path)`` (the format detected from the content) dispatch through it.
The table type is :class:`twrctl.tables.table.LookupTable`. Formats:

``csv`` -- the thesis's layout (appendix A.6.14-15, Tables B3.1-B3.8, the
    Simulink matrix ``K_Riccati_2D_4s`` of 165 x 54). Row 1 is
    ``[0, x4_1 .. x4_n4]`` (0 in the corner, then the 53 pitch rates
    -130..130 deg/s); then, for each of the 41 pitches x3 = -20..20 deg, one
    row per gain (K1, K2, K3, K4), each starting with that pitch:
    ``[x3_i, g(x3_i, x4_1) .. g(x3_i, x4_n4)]``. So 1 + 41 x 4 = 165 rows of
    1 + 53 = 54 numbers (with K5 or a fifth gain: 1 + 41 x 5 rows). Numbers
    only (MATLAB ``readmatrix`` gives the thesis's matrix), 17 significant
    digits; it carries no metadata and no checksum.
``json`` -- ``{"format": "twrctl-lut", "version": 1, ...meta..., "grid":
    {"x3_deg": {"lo", "hi", "step"}, "x4_deg_s": {...}}, "gains": [names],
    "K5": k5, "table": [[[g...] per x4] per x3], "sha256": ...}``; plain
    lists so that a numpy-free Python 3.5 program can read it.
``bin`` -- magic ``TWRLUT``, a fixed little-endian header (version, dtype,
    gain count, grid, K5, sha256), a short JSON of the remaining metadata,
    then the gains, C order ``[x3][x4][gain]``, float64 or float32.
``tidy`` -- one row per cell (pandas' and R's "tidy" layout):
    ``pitch [deg],pitch_rate [deg/s],K1 [V/rad],...``, pitch-major, 17
    significant digits; the units are in the header; reads back.
``c`` -- a C header, clean under ``gcc -std=c89 -pedantic -Wall -Wextra -Werror``:
    grid macros, the table as a ``const`` array and nearest / bilinear lookup
    functions, every name under a chosen prefix (``prefix="twr_lut"``:
    ``twr_lut_table``, ``twr_lut_nearest``, ``TWR_LUT_N3``, ...) so that several
    tables live in one program. Include it (definitions) in one .c file; other
    files define ``<PREFIX>_DECLARATIONS_ONLY`` first. Its metadata rides in a
    comment so that it reads back.
``mat`` -- MATLAB v5 (scipy.io.savemat): ``gains`` (n3 x n4 x g), ``x3_deg``,
    ``x4_deg_s``, ``gain_names``, ``units``, ``sha256``; written, not read.
``h5`` -- HDF5 (:mod:`twrctl.io.hdf5.table`): one dataset per gain with its units over
    the grid's dimension scales (xarray opens it with ``engine="h5netcdf"``), the
    metadata and sha256 as attributes; reads back.
"""
from __future__ import annotations

import json
import math
import re
import struct
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from .. import __version__
from ..io.guard.atomic import write_bytes
from ..io.hdf5.table import MAGIC as H5_MAGIC
from .catalog import CATALOG, FORMATS
from .table import (FORMAT, GAIN_UNITS, VERSION, LookupTable, LutError, check_axis,
                    check_finite, default_meta, gain_units, grid_axis, grid_dict, meta_out)

C_PREFIX = "twr_lut"
_C_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_MAGIC = b"TWRLUT\x00\x01"
# magic, version, dtype code, gain count, n3, n4, x3 lo/step, x4 lo/step, K5, sha256, meta bytes
_HEAD = struct.Struct("<8sHBBHHdddddd32sI")
_DTYPES = {1: np.dtype("<f4"), 2: np.dtype("<f8")}
#: largest table file read (the thesis's table is 80 kB as JSON)
MAX_TABLE_BYTES = 256 * 2**20


def check_prefix(prefix: str) -> str:
    """A C identifier for the header's names (LutError otherwise)."""
    if not _C_IDENT.match(prefix or "") or len(prefix) > 31:
        raise LutError(f"C prefix must be a C identifier of at most 31 characters "
                       f"(letters, digits, _; not starting with a digit), got {prefix!r}",
                       field="prefix")
    return prefix


# ------------------------------------------------------------------ writers

def to_json(table: LookupTable) -> str:
    doc = {"format": FORMAT, "version": VERSION}
    doc.update({k: v for k, v in meta_out(table).items() if k not in doc})
    doc["grid"] = grid_dict(table)
    doc["gains"] = list(table.gain_names)
    doc["K5"] = table.K5
    doc["table"] = table.gains.tolist()
    doc["sha256"] = table.sha256()
    return json.dumps(doc, indent=None, separators=(",", ":")) + "\n"


def to_csv(table: LookupTable) -> str:
    n3, n4, g = table.shape
    rows = [[0.0] + [float(v) for v in table.x4_deg_s]]
    for i in range(n3):
        for k in range(g):
            rows.append([float(table.x3_deg[i])] + table.gains[i, :, k].tolist())
    return "".join(",".join(_num(v) for v in r) + "\n" for r in rows)


def _num(v: float) -> str:
    if float(v).is_integer() and abs(v) < 1e15:
        return str(int(v))
    return repr(float(v))


def to_tidy(table: LookupTable) -> str:
    """One row per cell: pitch, rate, the gains; the units in the header."""
    units = gain_units(table)
    head = ["pitch [deg]", "pitch_rate [deg/s]"] + [f"{n} [{units.get(n) or '1'}]"
                                                    for n in table.gain_names]
    n3, n4, g = table.shape
    rows = [",".join(head)]
    for i in range(n3):
        for j in range(n4):
            rows.append(",".join([_num(table.x3_deg[i]), _num(table.x4_deg_s[j])]
                                 + [repr(float(v)) for v in table.gains[i, j]]))
    return "\n".join(rows) + "\n"


_TIDY_HEAD = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(?:\[(.*)\])?\s*$")


def from_tidy(text: str, src: str = "<tidy>") -> LookupTable:
    lines = [ln for ln in text.splitlines() if ln.strip()]
    cols = [_TIDY_HEAD.match(c) for c in lines[0].split(",")]
    if len(cols) < 3 or not all(cols) or [c.group(1) for c in cols[:2]] != ["pitch",
                                                                              "pitch_rate"]:
        raise LutError("not a tidy table: the header must be pitch [deg],pitch_rate [deg/s],"
                       "then one column per gain", source=src)
    try:
        M = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    except ValueError:
        raise LutError("tidy table: every row after the header must be numbers",
                       source=src) from None
    names = [c.group(1) for c in cols[2:]]
    if M.ndim != 2 or M.shape[1] != len(cols):
        raise LutError(f"tidy table: expected {len(cols)} numbers per row", source=src)
    x3, x4 = np.unique(M[:, 0]), np.unique(M[:, 1])
    if len(M) != len(x3) * len(x4) or not (np.array_equal(M[:, 0], np.repeat(x3, len(x4)))
                                           and np.array_equal(M[:, 1], np.tile(x4, len(x3)))):
        raise LutError("tidy table: expected one row per (pitch, rate) cell, pitch-major "
                       "with the rates ascending", source=src)
    for name, a in (("pitch", x3), ("pitch_rate", x4)):
        _check_uniform(a, name, src)
    gains = M[:, 2:].reshape(len(x3), len(x4), len(names))
    meta = default_meta(units={c.group(1): c.group(2) or "" for c in cols[2:]},
                        _read_as="tidy")
    return LookupTable(np.round(x3, 9), np.round(x4, 9), gains, names, None, meta)


def to_bin(table: LookupTable, dtype: str = "float64") -> bytes:
    code = 1 if dtype == "float32" else 2
    n3, n4, g = table.shape
    meta = meta_out(table)
    meta["gains"] = list(table.gain_names)
    mj = json.dumps(meta, separators=(",", ":")).encode()
    lo3, _, st3 = table.axis("x3")
    lo4, _, st4 = table.axis("x4")
    k5 = math.nan if table.K5 is None else float(table.K5)
    head = _HEAD.pack(_MAGIC, VERSION, code, g, n3, n4, lo3, st3, lo4, st4, k5, 0.0,
                      bytes.fromhex(table.sha256()), len(mj))
    payload = np.ascontiguousarray(table.gains, dtype=_DTYPES[code]).tobytes()
    return head + mj + payload


def to_c(table: LookupTable, dtype: str = "float64", prefix: str = C_PREFIX) -> str:
    """The C89 header (see the module docstring); every name under ``prefix``."""
    p = check_prefix(prefix)
    P = p.upper()
    ctype = "float" if dtype == "float32" else "double"
    fmt = "{:.9g}f" if dtype == "float32" else "{:.17g}"
    n3, n4, g = table.shape
    lo3, hi3, st3 = table.axis("x3")
    lo4, hi4, st4 = table.axis("x4")
    meta = meta_out(table)
    meta["gains"] = list(table.gain_names)
    meta["K5"] = table.K5
    meta["c_prefix"] = p
    meta["c_type"] = ctype
    meta_json = json.dumps(meta, separators=(",", ":")).replace("*/", "*\\/")  # JSON escape
    dims = f"[{P}_N3][{P}_N4][{P}_NG]"
    lines = [
        f"/* Gain lookup table written by twrctl {__version__}: u = -K x, x in rad, rad/s.",
        f" * {g} gains ({', '.join(table.gain_names)}) over pitch {lo3:g}..{hi3:g} deg "
        f"(step {st3:g}) x pitch rate {lo4:g}..{hi4:g} deg/s (step {st4:g}).",
        " * Lookups clamp to the table's range. C89. Include this file in one .c file;",
        f" * in any other, #define {P}_DECLARATIONS_ONLY before including it. */",
        f"/* twrctl-lut-meta: {meta_json} */",
        f"#ifndef {P}_H", f"#define {P}_H", "",
        f"#define {P}_N3 {n3}", f"#define {P}_N4 {n4}", f"#define {P}_NG {g}",
        f"#define {P}_X3_LO_DEG ({lo3!r})", f"#define {P}_X3_STEP_DEG ({st3!r})",
        f"#define {P}_X4_LO_DEG_S ({lo4!r})", f"#define {P}_X4_STEP_DEG_S ({st4!r})",
        f"#define {P}_HAS_K5 {0 if table.K5 is None else 1}",
    ]
    if table.K5 is not None:
        lines.append(f"#define {P}_K5 ({float(table.K5)!r})")
    lines += [
        f'#define {P}_SHA256 "{table.sha256()}"', "",
        f"extern const {ctype} {p}_table{dims};",
        f"/* K1.. at pitch x3 [deg], rate x4 [deg/s]: nearest neighbour (ties up, thesis "
        "A.6.14) */",
        f"void {p}_nearest(double x3, double x4, {ctype} *out);",
        "/* ... and bilinear inside the clamped range */",
        f"void {p}_bilinear(double x3, double x4, {ctype} *out);", "",
        f"#ifndef {P}_DECLARATIONS_ONLY",
        "#include <math.h>", "",
        f"const {ctype} {p}_table{dims} = {{",
    ]
    for i in range(n3):
        lines.append(f"  /* pitch {table.x3_deg[i]:g} deg */ {{")
        for j in range(n4):
            vals = ", ".join(fmt.format(v) for v in table.gains[i, j])
            lines.append(f"    {{{vals}}},")
        lines.append("  },")
    lines += ["};", "", _C_LOOKUP.replace("REAL", ctype).replace("PFX", p).replace("UPX", P),
              f"#endif /* {P}_DECLARATIONS_ONLY */", f"#endif /* {P}_H */", ""]
    return "\n".join(lines)


_C_LOOKUP = """static int PFX_index(double x, double lo, double step, int n) {
  int k = (int)floor((x - lo) / step + 0.5);
  return k < 0 ? 0 : (k > n - 1 ? n - 1 : k);
}

void PFX_nearest(double x3, double x4, REAL *out) {
  int i = PFX_index(x3, UPX_X3_LO_DEG, UPX_X3_STEP_DEG, UPX_N3);
  int j = PFX_index(x4, UPX_X4_LO_DEG_S, UPX_X4_STEP_DEG_S, UPX_N4);
  int k;
  for (k = 0; k < UPX_NG; ++k) out[k] = PFX_table[i][j][k];
}

static void PFX_cell(double x, double lo, double step, int n, int *i, double *f) {
  double s = (x - lo) / step;
  if (s < 0) s = 0;
  if (s > n - 1) s = n - 1;
  *i = (int)floor(s);
  if (*i > n - 2) *i = n - 2;
  if (*i < 0) *i = 0;
  *f = n > 1 ? s - *i : 0.0;
}

void PFX_bilinear(double x3, double x4, REAL *out) {
  int i, j, i1, j1, k;
  double a, b;
  PFX_cell(x3, UPX_X3_LO_DEG, UPX_X3_STEP_DEG, UPX_N3, &i, &a);
  PFX_cell(x4, UPX_X4_LO_DEG_S, UPX_X4_STEP_DEG_S, UPX_N4, &j, &b);
  i1 = UPX_N3 > 1 ? i + 1 : i;
  j1 = UPX_N4 > 1 ? j + 1 : j;
  for (k = 0; k < UPX_NG; ++k)
    out[k] = (REAL)((1 - a) * ((1 - b) * PFX_table[i][j][k] + b * PFX_table[i][j1][k])
                    + a * ((1 - b) * PFX_table[i1][j][k] + b * PFX_table[i1][j1][k]));
}
"""




def to_mat(table: LookupTable) -> bytes:
    """MATLAB v5 (scipy.io.savemat) bytes of :func:`twrctl.io.export.matlab.table_variables`."""
    from ..io.export.matlab import mat_bytes, table_variables

    return mat_bytes(table_variables(table))


def to_h5(table: LookupTable, dtype: str = "float64") -> bytes:
    from ..io.hdf5.table import h5_bytes

    meta = meta_out(table)
    attrs = {"format": FORMAT, "version": VERSION, "gain_names": list(table.gain_names),
             "K5": table.K5, "sha256": table.sha256(), "twrctl_version": __version__,
             "meta_json": {k: v for k, v in meta.items() if k not in ("format", "version")}}
    return h5_bytes(table.x3_deg, table.x4_deg_s, table.gains, list(table.gain_names),
                    meta["units"], attrs, dtype)


# ------------------------------------------------------------------ readers

def _axis_from_dict(d, name: str, src: str) -> np.ndarray:
    try:
        lo, hi, step = float(d["lo"]), float(d["hi"]), float(d["step"])
    except (KeyError, TypeError, ValueError):
        raise LutError("expected lo, hi and step numbers", source=src,
                       field=f"grid.{name}") from None
    try:
        check_axis(lo, hi, step, name)
    except ValueError as exc:
        raise LutError(str(exc), source=src, field=f"grid.{name}") from None
    return grid_axis(lo, hi, step)


def _verify(table: LookupTable, want: str | None, src: str) -> LookupTable:
    got = table.sha256()
    if want is not None and got != want:
        raise LutError(f"checksum mismatch: the file says sha256 {want[:12]}..., its gains "
                       f"hash to {got[:12]}... (the file is corrupt or was edited)",
                       source=src, field="sha256")
    return table


def _check_shape(gains: np.ndarray, n3: int, n4: int, g: int, src: str) -> None:
    if gains.shape != (n3, n4, g):
        raise LutError(f"table has shape {gains.shape}, but the grid and gain list say "
                       f"({n3}, {n4}, {g})", source=src, field="table")


def from_json(text: str, src: str = "<json>") -> LookupTable:
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise LutError(f"not valid JSON at line {exc.lineno}: {exc.msg}", source=src) from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise LutError(f"not a twrctl table (expected \"format\": \"{FORMAT}\")", source=src)
    if doc.get("version") != VERSION:
        raise LutError(f"table version {doc.get('version')!r} is not supported (this "
                       f"twrctl reads version {VERSION})", source=src, field="version")
    grid = doc.get("grid") or {}
    x3 = _axis_from_dict(grid.get("x3_deg"), "x3_deg", src)
    x4 = _axis_from_dict(grid.get("x4_deg_s"), "x4_deg_s", src)
    names = doc.get("gains")
    if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
        raise LutError("expected a list of gain names", source=src, field="gains")
    try:
        gains = np.asarray(doc["table"], dtype=float)
    except (KeyError, TypeError, ValueError):
        raise LutError("expected a nested list of numbers [x3][x4][gain]", source=src,
                       field="table") from None
    _check_shape(gains, len(x3), len(x4), len(names), src)
    meta = {k: v for k, v in doc.items() if k not in ("grid", "gains", "table", "sha256", "K5")}
    meta["_read_as"] = "json"
    k5 = doc.get("K5")
    table = LookupTable(x3, x4, gains, names, None if k5 is None else float(k5), meta)
    return _verify(table, doc.get("sha256"), src)


def from_csv(text: str, src: str = "<csv>") -> LookupTable:
    try:
        rows = [[float(v) for v in line.split(",")] for line in text.splitlines() if line.strip()]
    except ValueError:
        raise LutError("not a table: expected the thesis's numeric CSV layout (row 1: 0 and "
                       "the pitch rates; then one row per gain and pitch)", source=src) from None
    if len(rows) < 2 or len({len(r) for r in rows}) != 1 or len(rows[0]) < 2:
        raise LutError("expected a rectangular numeric matrix of at least 2 rows and 2 "
                       "columns (thesis layout)", source=src)
    M = np.asarray(rows)
    x4 = M[0, 1:]
    col = M[1:, 0]
    # a pitch value repeats once per gain: count the first run
    g = int(np.argmax(col != col[0])) if np.any(col != col[0]) else len(col)
    if g < 1 or len(col) % g:
        raise LutError(f"{len(col)} gain rows do not split into blocks of {g} per pitch",
                       source=src)
    x3 = col[::g]
    if not np.all(col.reshape(-1, g) == x3[:, None]):
        raise LutError("the first column must repeat each pitch once per gain row",
                       source=src)
    for name, a in (("x3 (first column)", x3), ("x4 (first row)", x4)):
        _check_uniform(a, name, src)
    gains = M[1:, 1:].reshape(len(x3), g, len(x4)).transpose(0, 2, 1).copy()
    names = ([f"K{k + 1}" for k in range(g)])
    meta = default_meta(units={n: GAIN_UNITS.get(n, "") for n in names}, _read_as="csv")
    return LookupTable(np.round(x3, 9), np.round(x4, 9), gains, names, None, meta)


def _check_uniform(a: np.ndarray, name: str, src: str) -> None:
    if len(a) > 1:
        d = np.diff(a)
        if not (np.all(d > 0) and np.allclose(d, d[0], rtol=1e-9, atol=1e-9)):
            raise LutError(f"grid {name} is not evenly spaced and increasing", source=src)


def from_bin(data: bytes, src: str = "<bin>") -> LookupTable:
    if len(data) < _HEAD.size:
        raise LutError("binary table is truncated (shorter than its header)", source=src)
    (magic, ver, code, g, n3, n4, lo3, st3, lo4, st4, k5, _res, sha,
     mlen) = _HEAD.unpack_from(data)
    if magic != _MAGIC:
        raise LutError("not a TWRLUT binary table (bad magic)", source=src)
    if ver != VERSION:
        raise LutError(f"table version {ver} is not supported (this twrctl reads {VERSION})",
                       source=src, field="version")
    if code not in _DTYPES:
        raise LutError(f"unknown dtype code {code}", source=src, field="dtype")
    dt = _DTYPES[code]
    start = _HEAD.size + mlen
    need = start + n3 * n4 * g * dt.itemsize
    if len(data) != need:
        raise LutError(f"binary table has {len(data)} bytes, its header says {need}",
                       source=src)
    try:
        meta = json.loads(data[_HEAD.size:start].decode())
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise LutError("binary table metadata is corrupt", source=src) from None
    names = meta.pop("gains", [f"K{k + 1}" for k in range(g)])
    if len(names) != g:
        raise LutError(f"header says {g} gains but names {len(names)}", source=src)
    gains = np.frombuffer(data, dtype=dt, offset=start).astype(float).reshape(n3, n4, g)
    meta["_read_as"] = "bin"
    table = LookupTable(np.round(lo3 + st3 * np.arange(n3), 9),
                        np.round(lo4 + st4 * np.arange(n4), 9), gains, names,
                        None if math.isnan(k5) else float(k5), meta)
    return _verify(table, sha.hex(), src)


_C_META = re.compile(r"/\* twrctl-lut-meta: (\{.*?\}) \*/")
_C_NUM = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def from_c(text: str, src: str = "<c>") -> LookupTable:
    mm = _C_META.search(text)
    if not mm:
        raise LutError("not a twrctl C header (metadata comment missing)", source=src)
    meta = json.loads(mm.group(1))
    p = meta.pop("c_prefix", C_PREFIX)
    meta.pop("c_type", None)
    P = p.upper()
    names = meta.pop("gains")
    k5 = meta.pop("K5", None)
    body = re.search(rf"{p}_table\[{P}_N3\]\[{P}_N4\]\[{P}_NG\] = \{{(.*?)\n\}};", text,
                     re.S) or re.search(r"twr_lut\[TWR_LUT_N3\]\[TWR_LUT_N4\]\[TWR_LUT_NG\] = "
                                        r"\{(.*?)\n\};", text, re.S)  # before prefixes
    if not body:
        raise LutError("not a twrctl C header (table missing)", source=src)
    defs = {k[len(P) + 1:]: v.strip("()") for k, v in
            re.findall(rf"#define ({P}_\w+) (\S+)", text)}
    n3, n4 = int(defs["N3"]), int(defs["N4"])
    inner = re.sub(r"/\*.*?\*/", "", body.group(1), flags=re.S)
    vals = np.array([float(v) for v in _C_NUM.findall(inner)])
    if re.search(rf"const float ({p}_table|twr_lut)\[", text):  # 9 digits: float32 exactly
        vals = vals.astype("<f4").astype(float)
    if vals.size != n3 * n4 * len(names):
        raise LutError(f"C table has {vals.size} numbers, its macros say "
                       f"{n3} x {n4} x {len(names)}", source=src)
    x3 = np.round(float(defs["X3_LO_DEG"]) + float(defs["X3_STEP_DEG"]) * np.arange(n3), 9)
    x4 = np.round(float(defs["X4_LO_DEG_S"]) + float(defs["X4_STEP_DEG_S"]) * np.arange(n4), 9)
    meta["_read_as"] = "c"
    table = LookupTable(x3, x4, vals.reshape(n3, n4, len(names)), names,
                        None if k5 is None else float(k5), meta)
    return _verify(table, defs.get("SHA256", "").strip('"') or None, src)


def from_h5(data: bytes, src: str = "<h5>") -> LookupTable:
    from ..io.hdf5.read import H5LinkError
    from ..io.hdf5.table import h5_parts

    try:
        parts = h5_parts(data)
    except H5LinkError as exc:
        raise LutError(str(exc).replace("the table's HDF5: ", "", 1), source=src) from None
    except (OSError, KeyError, ValueError, TypeError):
        raise LutError("not a readable twrctl table in HDF5 (expected the datasets x3_deg, "
                       "x4_deg_s and one per gain, and the attribute gain_names)",
                       source=src) from None
    attrs = parts["attrs"]
    if attrs.get("format") != FORMAT:
        raise LutError(f"not a twrctl table (expected the attribute format = {FORMAT})",
                       source=src)
    if attrs.get("version") != VERSION:
        raise LutError(f"table version {attrs.get('version')!r} is not supported (this "
                       f"twrctl reads version {VERSION})", source=src, field="version")
    x3, x4 = parts["x3_deg"], parts["x4_deg_s"]
    for name, a in (("x3_deg", x3), ("x4_deg_s", x4)):
        _check_uniform(a, name, src)
    gains = parts["gains"]
    _check_shape(gains, len(x3), len(x4), len(parts["names"]), src)
    try:
        meta = json.loads(attrs.get("meta_json", "{}"))
    except json.JSONDecodeError:
        raise LutError("the metadata attribute meta_json is not JSON", source=src) from None
    meta = {"format": FORMAT, "version": VERSION, **meta, "_read_as": "h5"}
    k5 = attrs.get("K5")
    table = LookupTable(np.round(x3, 9), np.round(x4, 9), gains, parts["names"],
                        None if k5 is None else float(k5), meta)
    return _verify(table, attrs.get("sha256"), src)


def _text(f: Callable[[str, str], LookupTable]) -> Callable[[bytes, str], LookupTable]:
    def read_text(data: bytes, src: str) -> LookupTable:
        return f(data.decode("utf-8"), src)
    return read_text


# ------------------------------------------------------------------ the registry

@dataclass(frozen=True)
class Format:
    """One table format: ``writer(table, dtype, prefix) -> bytes``, ``reader(bytes, src)``
    (None: written, not read), ``sniff(data, text)``: does this content look like it
    (None: the fallback), and the file suffixes (the first is the default)."""

    name: str
    suffixes: tuple[str, ...]
    writer: Callable[[LookupTable, str, str], bytes]
    reader: Callable[[bytes, str], LookupTable] | None = None
    sniff: Callable[[bytes, str | None], bool] | None = None

    @property
    def suffix(self) -> str:
        return self.suffixes[0]


def _utf8(s: str) -> bytes:
    return s.encode("utf-8")


#: name -> (writer, reader, sniff) of every format of :data:`~twrctl.tables.catalog.CATALOG`
#: (csv, numbers only, has no sniff: the fallback for a text nothing else recognises)
_CODECS = {
    "csv": (lambda t, d, p: _utf8(to_csv(t)), _text(from_csv), None),
    "tidy": (lambda t, d, p: _utf8(to_tidy(t)), _text(from_tidy),
             lambda data, text: text is not None and text.lstrip()[:5] == "pitch"),
    "json": (lambda t, d, p: _utf8(to_json(t)), _text(from_json),
             lambda data, text: text is not None and text.lstrip()[:1] == "{"),
    "bin": (lambda t, d, p: to_bin(t, d), from_bin,
            lambda data, text: data.startswith(_MAGIC[:6])),
    "c": (lambda t, d, p: _utf8(to_c(t, d, prefix=p)), _text(from_c),
          lambda data, text: text is not None and "twrctl-lut-meta:" in text[:4096]),
    "mat": (lambda t, d, p: to_mat(t), None, None),
    "h5": (lambda t, d, p: to_h5(t, d), from_h5,
           lambda data, text: data.startswith(H5_MAGIC)),
}
#: every format, in the command line's order (the catalog's)
REGISTRY: dict[str, Format] = {f.name: Format(f.name, f.suffixes, *_CODECS[f.name])
                               for f in CATALOG}
EXTENSIONS = {name: REGISTRY[name].suffix for name in FORMATS}
READABLE = tuple(n for n in FORMATS if REGISTRY[n].reader is not None)


def format_from_suffix(path: str | Path) -> str:
    """The format of a file name (the longest matching suffix, e.g. ``.tidy.csv``)."""
    path = Path(path)
    name = path.name.lower()
    best = None
    for fmt in REGISTRY.values():
        for suf in fmt.suffixes + (fmt.name,):
            if name.endswith("." + suf) and (best is None or len(suf) > len(best[1])):
                best = (fmt.name, suf)
    if best is None:
        known = ["." + EXTENSIONS[n] for n in FORMATS]
        raise LutError(f"cannot tell the table format from the extension {path.suffix!r} "
                       f"(use {', '.join(known[:-1])} or {known[-1]}, or give the format)",
                       source=str(path))
    return best[0]


def write(path: str | Path, table: LookupTable, fmt: str | None = None, *,
          dtype: str = "float64", prefix: str = C_PREFIX) -> Path:
    """Write ``table`` atomically in ``fmt`` (from the suffix when None)."""
    path = Path(path)
    fmt = fmt or format_from_suffix(path)
    if fmt not in REGISTRY:
        raise LutError(f"unknown format {fmt!r} (known: {', '.join(FORMATS)})")
    check_finite(table)
    if dtype not in ("float64", "float32"):
        raise LutError(f"dtype must be float64 or float32, got {dtype!r}")
    if dtype == "float32":
        table = replace(table, gains=table.gains.astype("<f4").astype("<f8"))
    data = REGISTRY[fmt].writer(table, dtype, prefix)
    write_bytes(path, data)
    return path


def encode(table: LookupTable, fmt: str, dtype: str = "float64",
           prefix: str = C_PREFIX) -> bytes:
    """The bytes ``write`` would write (e.g. to compare the sizes of the formats)."""
    return REGISTRY[fmt].writer(table, dtype, prefix)


def parse(data: bytes, src: str = "<table>") -> LookupTable:
    """A table from a file's bytes, its format recognised from the content."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = None
    readers = [f for f in REGISTRY.values() if f.reader is not None]
    for fmt in readers:
        if fmt.sniff is not None and fmt.sniff(data, text):
            return fmt.reader(data, src)
    fallback = [f for f in readers if f.sniff is None]  # a text nothing else recognised
    if text is not None and fallback:
        return fallback[0].reader(data, src)
    raise LutError("not a twrctl table (neither text nor the TWRLUT binary)", source=src)


def read(path: str | Path) -> LookupTable:
    """Read a table in any readable format (detected from the content)."""
    from ..io.guard.targets import TargetError, check_input

    path = Path(path)
    src = str(path)
    try:
        if check_input(path, "table").st_size > MAX_TABLE_BYTES:
            raise LutError(f"larger than {MAX_TABLE_BYTES // 2**20} MiB: not a table",
                           source=src)
        data = path.read_bytes()
    except TargetError as exc:
        msg = str(exc).removeprefix(f"{src}: ")
        raise LutError("table file not found" if msg == "file not found" else msg,
                       source=src) from None
    except OSError as exc:
        raise LutError(f"cannot read: {exc.strerror}", source=src) from None
    return parse(data, src)
