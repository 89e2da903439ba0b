"""Gain lookup tables on disk: the thesis's CSV layout, JSON, a compact binary, a C header.

A :class:`LookupTable` holds gains over a pitch x pitch-rate grid (degrees and
deg/s on the axes, SI gains: ``u = -K x`` with x in rad, rad/s; both motors get
the same voltage). Formats (``write(path, table, fmt)``, ``read(path)`` detects):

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

The checksum (``sha256``) is over the float64 little-endian C-order bytes of
the gains *as stored* (after any rounding to float32), so every format with a
checksum verifies it the same way.
"""
from __future__ import annotations

import hashlib
import json
import math
import re
import struct
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import __version__
from .atomic import write_bytes, write_text
from .implementation import check_axis
from .scenario import ScenarioError

FORMAT = "twrctl-lut"
VERSION = 1
FORMATS = ("csv", "tidy", "json", "bin", "c", "mat")
EXTENSIONS = {"csv": "csv", "tidy": "tidy.csv", "json": "json", "bin": "bin", "c": "h",
              "mat": "mat"}
READABLE = ("csv", "tidy", "json", "bin", "c")  # mat is written for MATLAB, not read back
C_PREFIX = "twr_lut"
_C_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
#: SI units of each gain of the robot (u = -K x, x in rad, rad/s, x5 in rad s)
GAIN_UNITS = {"K1": "V/rad", "K2": "V/(rad/s)", "K3": "V/rad", "K4": "V/(rad/s)",
              "K5": "V/(rad s)", "P31": "rad^2", "P32": "rad^2/s", "P33": "rad^2",
              "P34": "rad^2/s"}
#: the cart-pole's (force on the cart, x = [m, m/s, rad, rad/s])
CARTPOLE_UNITS = {"K1": "N/m", "K2": "N/(m/s)", "K3": "N/rad", "K4": "N/(rad/s)"}
_MAGIC = b"TWRLUT\x00\x01"
# magic, version, dtype code, gain count, n3, n4, x3 lo/step, x4 lo/step, K5, sha256, meta bytes
_HEAD = struct.Struct("<8sHBBHHdddddd32sI")
_DTYPES = {1: np.dtype("<f4"), 2: np.dtype("<f8")}


class LutError(ScenarioError):
    """A table (file) is unreadable, inconsistent or not for this scenario; ``str()`` names
    the file, the field and the problem."""


@dataclass
class LookupTable:
    x3_deg: np.ndarray  # (n3,) pitch grid [deg]
    x4_deg_s: np.ndarray  # (n4,) pitch-rate grid [deg/s]
    gains: np.ndarray  # (n3, n4, g), SI
    gain_names: list[str]  # ["K1".."K4"] (+ "K5") or ["P31".."P34"]
    K5: float | None = None  # the fixed K5 used with a K1..K4 table [V/(rad s)]
    meta: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.gains.shape)  # type: ignore[return-value]

    def axis(self, name: str) -> tuple[float, float, float]:
        """(lo, hi, step) of ``"x3"`` or ``"x4"``."""
        a = self.x3_deg if name == "x3" else self.x4_deg_s
        step = float(a[1] - a[0]) if len(a) > 1 else 0.0
        return float(a[0]), float(a[-1]), step

    def sha256(self) -> str:
        return table_sha256(self.gains)


def grid_axis(lo: float, hi: float, step: float) -> np.ndarray:
    """``lo, lo+step, .., hi`` (count from the rounded ratio; see :func:`check_axis`)."""
    n = int(round((hi - lo) / step)) + 1
    return np.round(lo + step * np.arange(n), 9)


def table_sha256(gains: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(gains, dtype="<f8").tobytes()).hexdigest()


def default_meta(**kw) -> dict:
    meta = {"format": FORMAT, "version": VERSION, "system": None, "controller": None,
            "model": None, "switch_angle_deg": None, "scenario": None,
            "scenario_sha256": None, "period_s": None, "vmax": None, "lookup": "nearest",
            "twrctl_version": __version__, "units": {}}
    meta.update(kw)
    return meta


# ------------------------------------------------------------------ writing

def write(path: str | Path, table: LookupTable, fmt: str | None = None, *,
          dtype: str = "float64", prefix: str = C_PREFIX) -> Path:
    """Write ``table`` atomically; ``fmt`` from the extension when None."""
    path = Path(path)
    fmt = fmt or format_from_suffix(path)
    check_finite(table)
    if dtype not in ("float64", "float32"):
        raise LutError(f"dtype must be float64 or float32, got {dtype!r}")
    if dtype == "float32":
        table = replace(table, gains=table.gains.astype("<f4").astype("<f8"))
    if fmt == "csv":
        write_text(path, to_csv(table))
    elif fmt == "tidy":
        write_text(path, to_tidy(table))
    elif fmt == "mat":
        from .matlab import save_mat, table_variables

        save_mat(path, table_variables(table))
    elif fmt == "json":
        write_text(path, to_json(table))
    elif fmt == "bin":
        write_bytes(path, to_bin(table, dtype))
    elif fmt == "c":
        write_text(path, to_c(table, dtype, prefix=prefix))
    else:
        raise LutError(f"unknown format {fmt!r} (known: {', '.join(FORMATS)})")
    return path


def write_json(path: str | Path, table: LookupTable) -> Path:
    return write(path, table, "json")


def format_from_suffix(path: Path) -> str:
    if path.name.lower().endswith(".tidy.csv"):
        return "tidy"
    suf = path.suffix.lower().lstrip(".")
    for fmt, ext in EXTENSIONS.items():
        if suf in (fmt, ext):
            return fmt
    raise LutError(f"cannot tell the table format from the extension {path.suffix!r} "
                   f"(use .csv, .tidy.csv, .json, .bin, .h or .mat, or give the format)",
                   source=str(path))


def check_prefix(prefix: str) -> str:
    """A C identifier for the header's names (LutError otherwise)."""
    if not _C_IDENT.match(prefix or "") or len(prefix) > 31:
        raise LutError(f"C prefix must be a C identifier of at most 31 characters "
                       f"(letters, digits, _; not starting with a digit), got {prefix!r}",
                       field="prefix")
    return prefix


def check_finite(table: LookupTable) -> None:
    bad = np.argwhere(~np.isfinite(table.gains))
    if len(bad):
        i, j, k = bad[0]
        raise LutError(f"{len(bad)} non-finite entries, the first {table.gain_names[k]} at "
                       f"pitch {table.x3_deg[i]:g} deg, rate {table.x4_deg_s[j]:g} deg/s: "
                       "refusing to write")


def _meta_out(table: LookupTable) -> dict:
    meta = default_meta()
    meta.update({k: v for k, v in table.meta.items()
                 if k not in ("format", "version") and not k.startswith("_")})
    units = dict(table.meta.get("units") or {})
    names = table.gain_names + (["K5"] if table.K5 is not None else [])
    meta["units"] = {n: units.get(n) or GAIN_UNITS.get(n, "") for n in names}
    return meta


def gain_units(table: LookupTable) -> dict[str, str]:
    """SI unit of each gain (and K5) of the table."""
    return _meta_out(table)["units"]


def grid_dict(table: LookupTable) -> dict:
    """``{"x3_deg": {lo, hi, step}, "x4_deg_s": {...}}``: the grid in every twrctl file
    and JSON document."""
    return _grid_dict(table)


def _grid_dict(table: LookupTable) -> dict:
    out = {}
    for key, name in (("x3_deg", "x3"), ("x4_deg_s", "x4")):
        lo, hi, step = table.axis(name)
        out[key] = {"lo": lo, "hi": hi, "step": step}
    return out


def to_json(table: LookupTable) -> str:
    doc = {"format": FORMAT, "version": VERSION}
    doc.update({k: v for k, v in _meta_out(table).items() if k not in doc})
    doc["grid"] = _grid_dict(table)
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
    meta = _meta_out(table)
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
    meta = _meta_out(table)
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


# ------------------------------------------------------------------ reading

#: largest table file read (the thesis's table is 80 kB as JSON)
MAX_TABLE_BYTES = 256 * 2**20


def read(path: str | Path) -> LookupTable:
    """Read a table in any of the four formats (detected from the content)."""
    from .targets import TargetError, check_input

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
    if data.startswith(_MAGIC[:6]):
        return from_bin(data, src)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise LutError("not a twrctl table (neither text nor the TWRLUT binary)",
                       source=src) from None
    head = text.lstrip()[:1]
    if head == "{":
        return from_json(text, src)
    if "twrctl-lut-meta:" in text[:4096]:
        return from_c(text, src)
    if text.lstrip()[:5] == "pitch":
        return from_tidy(text, src)
    return from_csv(text, src)


def read_json(path: str | Path) -> LookupTable:
    table = read(path)
    if table.meta.get("_read_as") != "json":
        raise LutError("not a JSON table", source=str(path))
    return table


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


# ------------------------------------------------------------------ grids

def parse_axis(text: str, name: str = "axis") -> tuple[float, float, float]:
    """``"lo:hi:step"`` or ``"lo:hi:Nn"`` (:mod:`twrctl.io.ranges`) -> (lo, hi, step),
    checked with :func:`check_axis`."""
    from .ranges import parse_range

    r = parse_range(text, name)
    lo, hi, step = r.lo, r.hi, round(r.step, 12)
    check_axis(lo, hi, step, name)
    return lo, hi, step


def ram_bytes_python(table: LookupTable) -> int:
    """Estimated RAM of the table as nested Python lists of floats (the on-robot reader)."""
    n3, n4, g = table.shape
    float_obj, ptr, list_hdr = 24, 8, 56  # CPython 32/64-bit upper bound
    return n3 * n4 * g * (float_obj + ptr) + n3 * n4 * list_hdr + n3 * (list_hdr + n4 * ptr)
