"""Gain table reader for the robot: the twrctl-lut JSON form, pure standard library.

Runs on the brick's Python 3.5 (no numpy) and on the host. A table holds
K1..K4 (optionally K5) over a pitch x pitch-rate grid (deg, deg/s); lookups
clamp to the grid, by nearest neighbour (ties up, thesis A.6.14) or bilinear.
The checksum is the sha256 of the gains as float64 little-endian in C order
[x3][x4][gain], the same as ``twrctl.tables.table.table_sha256``.
"""
import hashlib
import json
import math
import struct

FORMAT = "twrctl-lut"
VERSION = 1
GAINS4 = ["K1", "K2", "K3", "K4"]
GAINS5 = GAINS4 + ["K5"]
LOOKUPS = ("nearest", "bilinear")


class TableError(ValueError):
    """The table cannot drive this robot; ``str()`` names the file and the field."""

    def __init__(self, message, source=None, field=None):
        self.source = source
        self.field = field
        where = ": ".join(x for x in (source, field) if x)
        ValueError.__init__(self, where + ": " + message if where else message)


def table_sha256(rows):
    """sha256 hex of a nested [x3][x4][gain] list as float64 little-endian, C order."""
    h = hashlib.sha256()
    for row in rows:
        for cell in row:
            h.update(struct.pack("<%dd" % len(cell), *cell))
    return h.hexdigest()


def _number(doc, key, source, positive=False, prefix=""):
    v = doc.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise TableError("expected a finite number, got %r" % (v,), source, prefix + key)
    if positive and not v > 0:
        raise TableError("must be > 0, got %r" % (v,), source, prefix + key)
    return float(v)


class Axis(object):
    """An evenly spaced grid axis lo, lo+step, .., hi."""

    def __init__(self, spec, name, source):
        field = "grid." + name
        if not isinstance(spec, dict):
            raise TableError("expected {\"lo\", \"hi\", \"step\"}", source, field)
        lo = _number(spec, "lo", source, prefix=field + ".")
        hi = _number(spec, "hi", source, prefix=field + ".")
        step = _number(spec, "step", source, True, field + ".")
        if not lo < hi:
            raise TableError("lo (%g) must be below hi (%g)" % (lo, hi), source, field)
        n = (hi - lo) / step
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise TableError("step %g does not divide %g..%g" % (step, lo, hi), source, field)
        k0 = -lo / step
        if not lo <= 0.0 <= hi or abs(k0 - round(k0)) > 1e-9 * max(1.0, abs(k0)):
            raise TableError("the grid %g..%g (step %g) does not hold the upright (0); "
                             "this table cannot balance the robot" % (lo, hi, step),
                             source, field)
        self.lo, self.hi, self.step, self.n = lo, hi, step, int(round(n)) + 1

    def nearest(self, x):
        k = int(math.floor((x - self.lo) / self.step + 0.5))
        return 0 if k < 0 else (self.n - 1 if k >= self.n else k)

    def cell(self, x):
        """(i, f): lower index and fraction in [0, 1], clamped to the axis."""
        s = (x - self.lo) / self.step
        s = 0.0 if s < 0.0 else (self.n - 1.0 if s > self.n - 1.0 else s)
        i = int(s)
        if i > self.n - 2:
            i = self.n - 2
        return i, s - i


class Table(object):
    """A validated gain table; ``gains(pitch_deg, rate_deg_s)`` -> (K1, K2, K3, K4, K5)."""

    def __init__(self, doc, source=None):
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise TableError("not a twrctl gain table (expected \"format\": \"%s\")"
                             % FORMAT, source)
        if doc.get("version") != VERSION:
            raise TableError("version %r is not supported (this program reads %d)"
                             % (doc.get("version"), VERSION), source, "version")
        if doc.get("system") != "twr":
            raise TableError("the table is for system %r, this robot is a two-wheeled robot "
                             "(\"twr\")" % (doc.get("system"),), source, "system")
        names = doc.get("gains")
        if names not in (GAINS4, GAINS5):
            raise TableError("expected gains %s (optionally with K5), got %r"
                             % (GAINS4, names), source, "gains")
        self.ng = len(names)
        self.k5 = None
        if self.ng == 4:
            self.k5 = _number(doc, "K5", source)
        self.period = _number(doc, "period_s", source, True)
        self.vmax = _number(doc, "vmax", source, True)
        self.lookup = doc.get("lookup", "nearest")
        if self.lookup not in LOOKUPS:
            raise TableError("expected one of %s, got %r" % (", ".join(LOOKUPS), self.lookup),
                             source, "lookup")
        grid = doc.get("grid")
        if not isinstance(grid, dict):
            raise TableError("expected x3_deg and x4_deg_s axes", source, "grid")
        self.x3 = Axis(grid.get("x3_deg"), "x3_deg", source)
        self.x4 = Axis(grid.get("x4_deg_s"), "x4_deg_s", source)
        self.rows = self._rows(doc.get("table"), source)
        want = doc.get("sha256")
        got = table_sha256(self.rows)
        if want != got:
            raise TableError("checksum mismatch: the file says %s, its gains hash to %s "
                             "(corrupt or edited table)" % (str(want)[:16], got[:16]),
                             source, "sha256")
        self.sha256 = got
        self.meta = dict((k, v) for k, v in doc.items() if k not in ("table",))
        self._flat = [tuple(cell) for row in self.rows for cell in row]
        self._fn = self._nearest if self.lookup == "nearest" else self._bilinear

    def _rows(self, rows, source):
        shape = "%d x %d x %d" % (self.x3.n, self.x4.n, self.ng)
        if not isinstance(rows, list) or len(rows) != self.x3.n:
            raise TableError("expected %s numbers [x3][x4][gain] for the grid" % shape,
                             source, "table")
        for i, row in enumerate(rows):
            if not isinstance(row, list) or len(row) != self.x4.n:
                raise TableError("row %d: expected %d cells (grid x4_deg_s)" % (i, self.x4.n),
                                 source, "table")
            for j, cell in enumerate(row):
                ok = isinstance(cell, list) and len(cell) == self.ng and all(
                    isinstance(v, (int, float)) and not isinstance(v, bool)
                    and math.isfinite(v) for v in cell)
                if not ok:
                    raise TableError("cell [%d][%d]: expected %d finite gains, got %r"
                                     % (i, j, self.ng, cell), source, "table")
        return [[[float(v) for v in cell] for cell in row] for row in rows]

    def _k(self, cell):
        return tuple(cell) + (self.k5,) if self.ng == 4 else tuple(cell)

    def _nearest(self, p, r):
        return self._flat[self.x3.nearest(p) * self.x4.n + self.x4.nearest(r)]

    def _bilinear(self, p, r):
        i, a = self.x3.cell(p)
        j, b = self.x4.cell(r)
        n4, fl = self.x4.n, self._flat
        i1 = i + 1 if self.x3.n > 1 else i
        j1 = j + 1 if n4 > 1 else j
        c00, c01, c10, c11 = fl[i * n4 + j], fl[i * n4 + j1], fl[i1 * n4 + j], fl[i1 * n4 + j1]
        return tuple((1 - a) * ((1 - b) * c00[k] + b * c01[k]) + a * ((1 - b) * c10[k]
                     + b * c11[k]) for k in range(self.ng))

    def gains(self, pitch_deg, rate_deg_s):
        """K1..K5 at a pitch [deg] and pitch rate [deg/s], clamped to the grid."""
        return self._k(self._fn(pitch_deg, rate_deg_s))

    def summary(self):
        return {"sha256": self.sha256, "period_s": self.period, "vmax": self.vmax,
                "lookup": self.lookup, "gains": self.ng, "K5": self.k5,
                "grid": [[self.x3.lo, self.x3.hi, self.x3.step],
                         [self.x4.lo, self.x4.hi, self.x4.step]],
                "controller": self.meta.get("controller"), "model": self.meta.get("model"),
                "scenario": self.meta.get("scenario")}


def parse(text, source=None):
    try:
        doc = json.loads(text)
    except ValueError as exc:
        raise TableError("not valid JSON (%s)" % exc, source)
    return Table(doc, source)


def load(path):
    try:
        with open(path, "r", encoding="utf-8") as fh:
            text = fh.read()
    except (IOError, OSError) as exc:
        raise TableError("cannot read the table (%s)" % (exc.strerror or exc), path)
    return parse(text, path)
