"""Controllability and observability maps of the SDC models (thesis 6.4, appendix A.6.1-A.6.6).

For every cell of a grid over pitch x3 [deg], pitch rate x4 [deg/s] (and the
soft-constraint state x6 [V] of the 6-state system) the frozen pair
A(x), B(x) is tested the way the thesis's MATLAB does it, and then asked
*why* a test fails:

* ``rank``: rank of the Krylov matrix ``[B AB ... A^(n-1)B]`` (eq. 5.7) or of
  ``[C; CA; ...; CA^(n-1)]`` (eq. 5.17) with MATLAB's ``rank`` rule, singular
  values above ``tol = max(size) * eps(sigma_max)`` (or ``rtol * sigma_max``).
* ``sigma_ratio``: sigma_n / sigma_1 of that matrix, a degree of controllability;
  the rule calls the cell rank deficient when it is below ``max(size) * eps``.
* ``rank_exact``: the rank over the rationals of the same Krylov matrix built
  from the floating-point A(x), B(x) without rounding (modular arithmetic
  over two 29-bit primes: a lower bound that is exact with overwhelming
  probability). No tolerance is involved.
* ``rank_structural``: the generic rank of the zero pattern of A(x), B(x): no
  values of the nonzero entries can give more (structural controllability).

A cell is ``full`` when ``rank == n``; otherwise ``structural`` when the zero
pattern forbids full rank, ``exact`` when the matrices are exactly singular
although the pattern allows full rank, and ``numerical`` when the exact rank is
full and only the tolerance, swamped by the size of A(x), loses it.

The systems: cart-pole 4 states (eq. 4.10), TWR 5 states (eq. 4.61/6.34/6.35,
as appendix A.6.2 maps them) or 4 (without the wheel integral x5), and the
soft-constrained TWR with 6 states (eq. 6.13, A.6.3): A_a = [[A5, B5 phi/x6],
[0]], B_a = e6. Observability uses C = I (A.6.4-A.6.6) unless outputs are given.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from ..jit import njit

from ..io.hdf5 import maps as map_h5
from ..io.hdf5.maps import CLASS_NAMES
from ..models import registry, soft
from ..models.params import EV3_BATTERY_V

FULL, NUMERICAL, STRUCTURAL, EXACT, UNDEFINED = range(5)  # the codes of map_h5.CLASS_NAMES
CLASS_HELP = {
    "full": "rank = n by the tolerance rule",
    "numerical": "exactly full rank; the tolerance, swamped by the size of A(x), loses it",
    "structural": "the zero pattern of the matrices allows no full rank",
    "exact": "exactly singular at this point although the zero pattern allows full rank",
    "undefined": "A(x) or B(x) is not finite here",
}
#: two primes below 2^29: products of residues fit in int64 with room for a 6-term sum
PRIMES = (536870909, 536870879)
_EPS = np.finfo(float).eps
#: bytes held per grid cell (ranks int8 x4, sigma ratio, sigma max, tolerance f8)
BYTES_PER_CELL = 4 + 3 * 8
#: measured cost of one cell with a 50-entry test matrix (5x10 Krylov, all tests)
SECONDS_PER_CELL = 1.2e-5
CHUNK = 32768


# ------------------------------------------------------------------ grids

@dataclass(frozen=True)
class GridAxis:
    """A uniform grid of ``n`` values of one state, in display units (deg, deg/s, V)."""

    name: str  # "x3" | "x4" | "x6"
    lo: float
    hi: float
    n: int
    units: str

    def values(self) -> np.ndarray:
        if self.n == 1:
            return np.array([self.lo])
        v = self.lo + (self.hi - self.lo) * np.arange(self.n) / (self.n - 1)
        v[np.abs(v) < 1e-12 * (self.hi - self.lo)] = 0.0  # hit 0 exactly (Model B's pole)
        return v

    @property
    def step(self) -> float:
        return (self.hi - self.lo) / (self.n - 1) if self.n > 1 else 0.0

    def text(self) -> str:
        return f"{self.lo:g}:{self.hi:g}:{self.n}n"


def axis_key(a: "GridAxis") -> str:
    """The JSON key of an axis, with its unit: x3_deg, x4_deg_s, x6_V."""
    return f"{a.name}_{a.units.replace('/', '_')}"


def parse_axis(text: str, name: str, units: str, label: str | None = None) -> GridAxis:
    """``"lo:hi:step"`` or ``"lo:hi:Nn"`` (:mod:`twrctl.io.schema.ranges`) -> :class:`GridAxis`;
    ValueError with a message for the user, naming the axis as ``label`` (default
    ``name``; the CLI's flag)."""
    from ..io.schema.ranges import parse_range

    r = parse_range(text, label or name, units)
    return GridAxis(name, r.lo, r.hi, r.n, units)


def default_axes(system: str, n_states: int, kind: str, n2: int = 401,
                 n3: int = 61) -> list[GridAxis]:
    """The plant's default grid of a map (:attr:`Plant.map_defaults`; the thesis's ranges
    of appendix A.6.1-A.6.6 for its plants), 401 points per axis (61 in 3-D)."""
    try:
        r3, r4, r6 = registry.get(system).map_defaults[(n_states, kind)]
    except KeyError:
        raise ValueError(f"the {system} has no {n_states}-state {kind} map") from None
    n = n2 if r6 is None else n3
    axes = [GridAxis("x3", *r3, n, "deg"), GridAxis("x4", *r4, n, "deg/s")]
    if r6 is not None:
        axes.append(GridAxis("x6", *r6, n, "V"))
    return axes


# ------------------------------------------------------------------ the system mapped

@dataclass(frozen=True)
class MapSpec:
    """Which matrices a map tests (numbers only; build with :func:`spec_from_problem`)."""

    system: str  # a registered plant (models/registry.py)
    const: np.ndarray  # model constants (the design model the controller sees)
    form: str  # A | B | C | AB | SDC
    switch_deg: float = 10.0
    n_states: int = 5  # the plant's, fewer (TWR 4: no x5), or one more (soft constraint)
    kind: str = "ctrb"  # "ctrb" | "obsv"
    outputs: tuple[int, ...] | None = None  # measured states (0-based) for obsv; None: C = I
    vmax: float = EV3_BATTERY_V  # soft constraint: phi saturates at +-vmax [V]
    phi_variant: str = "sine"  # "sine" (eq. 6.7) | "clamp" (the thesis's K5 helper)
    rtol: float | None = None  # None: MATLAB's max(size) * eps(sigma_max)

    @property
    def plant(self) -> registry.Plant:
        return registry.get(self.system)

    @property
    def soft(self) -> bool:
        """The soft constraint's augmented system (one input state more)."""
        return self.n_states == self.plant.n_states + 1

    @property
    def n_inputs(self) -> int:
        return 1 if self.soft else self.plant.n_inputs

    @property
    def dims(self) -> int:
        return 3 if self.soft else 2

    def C(self) -> np.ndarray:
        rows = range(self.n_states) if self.outputs is None else self.outputs
        return np.eye(self.n_states)[list(rows)]

    def matrix_shape(self) -> tuple[int, int]:
        n = self.n_states
        if self.kind == "ctrb":
            return n, n * self.n_inputs
        return n * len(self.C()), n

    def tolerance_rule(self) -> str:
        r, c = self.matrix_shape()
        if self.rtol is None:
            return (f"MATLAB rank: singular values above max(size) * eps(sigma_max) = "
                    f"{max(r, c)} * eps(sigma_max), i.e. sigma ratio <= {max(r, c) * _EPS:.3g}"
                    " is rank deficient")
        return f"singular values above rtol * sigma_max, rtol = {self.rtol:g}"

    def relative_tolerance(self) -> float:
        return self.rtol if self.rtol is not None else max(self.matrix_shape()) * _EPS

    def describe(self) -> str:
        what = "controllability" if self.kind == "ctrb" else "observability"
        pl = self.plant
        plant = pl.short
        model = pl.form_labels.get(self.form, f"Model {self.form}" if len(pl.forms) > 1
                                   else f"{self.form} form")
        if self.form == "AB":
            model += f" (A inside |pitch| <= {self.switch_deg:g} deg)"
        extra = ""
        if self.soft:
            extra = f", soft constraint phi = {self.phi_variant}, Vmax {self.vmax:g} V"
        elif self.n_states < pl.n_states:
            extra = ", " + pl.map_help.get(self.n_states, f"states x1..x{self.n_states}")
        out = ""
        if self.kind == "obsv":
            out = (", C = I" if self.outputs is None else
                   ", y = " + ", ".join(f"x{i + 1}" for i in self.outputs))
        return f"{what} of the {self.n_states}-state {plant}, {model}{extra}{out}"


class MapSpecError(ValueError):
    """A map :func:`spec_from_problem` cannot make; ``parameter`` names its argument at
    fault (a front end says it in its own words: the CLI's ``--states``)."""

    def __init__(self, parameter: str, message: str):
        super().__init__(f"{parameter}: {message}")
        self.parameter, self.message = parameter, message


def spec_from_problem(problem, *, kind: str = "ctrb", n_states: int | None = None,
                      outputs: tuple[int, ...] | None = None,
                      rtol: float | None = None) -> MapSpec:
    """The map of a scenario's design model (the pair its freezing controller solves)."""
    soft_sat = getattr(problem, "saturation", "none") == "soft"
    plant = registry.get(problem.system)
    if n_states is None:
        n_states = plant.n_states + (1 if soft_sat else 0)
    allowed = tuple(sorted({n for n, _ in plant.map_defaults}))
    if n_states not in allowed:
        raise MapSpecError("n_states", f"the {problem.system} maps have "
                         f"{' or '.join(map(str, allowed))} states, got {n_states}")
    if outputs is not None:
        bad = [i + 1 for i in outputs if not 0 <= i < n_states]
        if bad or not outputs:
            raise MapSpecError("outputs", f"states are numbered 1..{n_states}, got "
                             f"{', '.join(map(str, bad)) or 'none'}")
        if kind != "obsv":
            raise MapSpecError("outputs", "apply to observability maps only (kind='obsv')")
    vmax = problem.vmax if math.isfinite(problem.vmax) else EV3_BATTERY_V
    return MapSpec(system=problem.system, const=np.asarray(problem.design_const, float),
                   form=problem.form, switch_deg=problem.switch_deg, n_states=n_states,
                   kind=kind, outputs=outputs, vmax=vmax,
                   phi_variant=getattr(getattr(problem, "soft", None), "phi", "sine"),
                   rtol=rtol)


# ------------------------------------------------------------------ matrices

def augment_grid(A5, B5, x6, vmax: float, variant: str = "sine"):
    """Vectorised soft-constraint augmentation (eq. 6.13, A.6.3): A_a, B_a over cells.

    ``x6`` broadcasts against the leading axes of ``A5``; phi(x6)/x6 comes from
    :func:`twrctl.models.soft.phi_over_x6` (1e-20 for an exact zero).
    """
    code = soft.PHI_CLAMP if variant == "clamp" else soft.PHI_SINE
    x6 = np.asarray(x6, dtype=float)
    uniq, inv = np.unique(x6, return_inverse=True)
    r = np.array([soft.phi_over_x6(float(v), float(vmax), code) for v in uniq])[inv]
    r = r.reshape(x6.shape)
    lead = np.broadcast_shapes(A5.shape[:-2], x6.shape)
    Aa = np.zeros(lead + (6, 6))
    Aa[..., :5, :5] = A5
    Aa[..., :5, 5] = B5.sum(axis=-1) * r[..., None]  # B5 [phi, phi]' / x6
    Ba = np.zeros(lead + (6, 1))
    Ba[..., 5, 0] = 1.0
    return Aa, Ba


def plane_matrices(spec: MapSpec, x3_rad, x4_rad):
    """A(x), B(x) of the plant's model, or of its first ``n_states`` states (the TWR
    without x5); the soft constraint's system is augmented per x6 afterwards."""
    A, B = spec.plant.sdc_grid(x3_rad, x4_rad, spec.const, spec.form, spec.switch_deg)
    n = spec.n_states
    if n < A.shape[-1]:
        return A[..., :n, :n], B[..., :n, :]
    return A, B


def ctrb(A, B) -> np.ndarray:
    """``[B AB ... A^(n-1)B]`` over stacked matrices (eq. 5.7)."""
    blocks = [B]
    for _ in range(A.shape[-1] - 1):
        blocks.append(A @ blocks[-1])
    return np.concatenate(blocks, axis=-1)


def obsv(A, C) -> np.ndarray:
    """``[C; CA; ...; CA^(n-1)]`` over stacked matrices (eq. 5.17)."""
    C = np.broadcast_to(C, A.shape[:-2] + C.shape[-2:])
    blocks = [C]
    for _ in range(A.shape[-1] - 1):
        blocks.append(blocks[-1] @ A)
    return np.concatenate(blocks, axis=-2)


def svd_rank(M, rtol: float | None = None):
    """(rank, sigma_n / sigma_1, sigma_1, tol) of stacked matrices, MATLAB's rule by default."""
    s = np.linalg.svd(M, compute_uv=False)
    smax = s[..., 0]
    if rtol is None:
        tol = max(M.shape[-2:]) * np.spacing(smax)  # MATLAB: max(size(A)) * eps(norm(A))
    else:
        tol = rtol * smax
    rank = (s > tol[..., None]).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(smax > 0, s[..., -1] / np.where(smax > 0, smax, 1.0), 0.0)
    return rank, ratio, smax, tol


# ------------------------------------------------------------------ exact rank, GF(p)

@njit(cache=True)
def _residues(X, p, pow2, out):
    """X times the power of two that makes it an integer matrix, mod p.

    A float is m 2^(e-53) with m a 53-bit integer, so X 2^(53 - min e) is an
    exact integer matrix; a positive factor per matrix leaves every rank
    unchanged. ``pow2[k] = 2^k mod p``.
    """
    emin = 1 << 30
    for i in range(X.shape[0]):
        for j in range(X.shape[1]):
            if X[i, j] != 0.0:
                emin = min(emin, math.frexp(X[i, j])[1])
    for i in range(X.shape[0]):
        for j in range(X.shape[1]):
            v = X[i, j]
            if v == 0.0:
                out[i, j] = 0
            else:
                m, e = math.frexp(v)
                r = np.int64(m * 9007199254740992.0) % p  # m 2^53 is an exact integer
                if r < 0:
                    r += p
                out[i, j] = r * pow2[e - emin] % p


@njit(cache=True)
def _rank_rows(M, p):
    """Rank over GF(p) of an integer matrix (Gaussian elimination in place)."""
    R, n = M.shape
    r = 0
    for j in range(n):
        piv = -1
        for i in range(r, R):
            if M[i, j] != 0:
                piv = i
                break
        if piv < 0:
            continue
        for c in range(n):
            t = M[r, c]
            M[r, c] = M[piv, c]
            M[piv, c] = t
        pv = M[r, j]
        for i in range(r + 1, R):  # fraction-free: row_i <- pv row_i - f row_r
            f = M[i, j]
            if f != 0:
                f = p - f
                for c in range(j, n):
                    M[i, c] = (M[i, c] * pv + f * M[r, c]) % p
        r += 1
        if r == R:
            break
    return r


@njit(cache=True)
def _gf_ranks(Ar, Xr, p, out):
    """Rank of [X AX ... A^(n-1)X] over GF(p) from residues, for each stacked pair."""
    N, n, _ = Ar.shape
    m = Xr.shape[2]
    M = np.zeros((n * m, n), dtype=np.int64)  # rows: (A^k x_j)'
    v = np.zeros((n, m), dtype=np.int64)
    w = np.zeros((n, m), dtype=np.int64)
    for c in range(N):
        v[:, :] = Xr[c]
        for k in range(n):
            for j in range(m):
                for i in range(n):
                    M[k * m + j, i] = v[i, j]
            for i in range(n):
                for j in range(m):
                    s = 0  # <= n products below p^2 < 2^58: no overflow
                    for l in range(n):
                        s += Ar[c, i, l] * v[l, j]
                    w[i, j] = s % p
            v[:, :] = w
        out[c] = _rank_rows(M, p)


@njit(cache=True)
def _all_residues(X, p, pow2, out):
    for c in range(X.shape[0]):
        _residues(X[c], p, pow2, out[c])


def _pow2_table(p: int) -> np.ndarray:
    """2^k mod p for every exponent gap of two doubles (k < 2200)."""
    t = np.empty(2200, dtype=np.int64)
    v = 1
    for k in range(2200):
        t[k] = v
        v = v * 2 % p
    return t


_POW2 = {p: _pow2_table(p) for p in PRIMES}


def _ranks_modp(Ar, Xr, kind: str, p: int) -> np.ndarray:
    """GF(p) ranks; observability by duality, rank obsv(A, C) = rank ctrb(A', C')."""
    if kind != "ctrb":
        Ar = np.ascontiguousarray(np.swapaxes(Ar, -1, -2))
        Xr = np.ascontiguousarray(np.swapaxes(Xr, -1, -2))
    out = np.zeros(len(Ar), dtype=np.int64)
    _gf_ranks(Ar, Xr, p, out)
    return out


def to_modp(X, p: int) -> np.ndarray:
    """Residues mod p of each stacked float matrix scaled to an exact integer matrix."""
    X = np.ascontiguousarray(X, dtype=float)
    out = np.zeros(X.shape, dtype=np.int64)
    _all_residues(X.reshape((-1,) + X.shape[-2:]), p, _POW2[p],
                  out.reshape((-1,) + X.shape[-2:]))
    return out


def exact_rank(A, BC, kind: str = "ctrb") -> np.ndarray:
    """Rank over the rationals of the test matrix of the floating-point pair (no tolerance).

    GF(p) ranks never exceed the rational rank; two primes make a shortfall
    (p dividing every minor of the full size) practically impossible.
    """
    best = None
    for p in PRIMES:
        r = _ranks_modp(to_modp(A, p), to_modp(BC, p), kind, p)
        best = r if best is None else np.maximum(best, r)
    return best


def structural_rank(A, BC, kind: str = "ctrb", seed: int = 0) -> np.ndarray:
    """Generic rank of the zero pattern: random values in place of the nonzero entries."""
    N = len(A)
    pat = np.concatenate([(A != 0).reshape(N, -1), (BC != 0).reshape(N, -1)], axis=1)
    uniq, first, inv = np.unique(np.packbits(pat, axis=1), axis=0, return_index=True,
                                 return_inverse=True)
    mA, mB = A[first] != 0, BC[first] != 0
    rng = np.random.default_rng(seed)
    best = np.zeros(len(uniq), dtype=np.int64)
    for p in PRIMES:
        rA = np.where(mA, rng.integers(1, p, size=mA.shape), 0).astype(np.int64)
        rB = np.where(mB, rng.integers(1, p, size=mB.shape), 0).astype(np.int64)
        best = np.maximum(best, _ranks_modp(rA, rB, kind, p))
    return best[inv.ravel()]


# ------------------------------------------------------------------ evaluation

FIELDS = ("rank", "rank_exact", "rank_structural", "sigma_ratio", "sigma_max", "tolerance",
          "cls")


def classify(rank, rank_exact, rank_structural, n, finite) -> np.ndarray:
    cls = np.full(np.shape(rank), NUMERICAL, dtype=np.int8)
    cls[rank_exact < n] = EXACT
    cls[rank_structural < n] = STRUCTURAL
    cls[rank >= n] = FULL
    cls[~finite] = UNDEFINED
    return cls


def evaluate_pairs(spec: MapSpec, A, B) -> dict:
    """All tests for flat stacks of (A, B); returns per-cell arrays named as :data:`FIELDS`."""
    n = spec.n_states
    finite = np.isfinite(A).all(axis=(-2, -1)) & np.isfinite(B).all(axis=(-2, -1))
    if not finite.all():  # keep the tests finite; those cells are reported undefined
        A = np.where(finite[:, None, None], A, 0.0)
        B = np.where(finite[:, None, None], B, 0.0)
    if spec.kind == "ctrb":
        BC = B
        if B.shape[-1] == 2 and np.array_equal(B[..., 0], B[..., 1]):
            BC = B[..., :1]  # equal columns (vl = vr) add nothing to any rank
        with np.errstate(over="ignore", invalid="ignore"):
            M = ctrb(A, B)
    else:
        BC = np.broadcast_to(spec.C(), A.shape[:-2] + spec.C().shape).copy()
        with np.errstate(over="ignore", invalid="ignore"):
            M = obsv(A, BC)
    big = ~np.isfinite(M).all(axis=(-2, -1))
    finite &= ~big
    M = np.where(finite[:, None, None], M, 0.0)
    rank, ratio, smax, tol = svd_rank(M, spec.rtol)
    r_exact = exact_rank(A, BC, spec.kind)
    r_struct = structural_rank(A, BC, spec.kind)
    out = {"rank": rank, "rank_exact": r_exact, "rank_structural": r_struct,
           "sigma_ratio": ratio, "sigma_max": smax, "tolerance": tol}
    out["cls"] = classify(rank, r_exact, r_struct, n, finite)
    for k in ("rank", "rank_exact", "rank_structural"):
        out[k] = np.where(finite, out[k], -1).astype(np.int8)
    for k in ("sigma_ratio", "sigma_max", "tolerance"):
        out[k] = np.where(finite, out[k], np.nan)
    return out


def evaluate_points(spec: MapSpec, x3_deg, x4_deg, x6=None) -> dict:
    """The tests at arbitrary states (e.g. a trajectory's samples), chunked."""
    x3 = np.radians(np.asarray(x3_deg, float)).ravel()
    x4 = np.radians(np.asarray(x4_deg, float)).ravel()
    if spec.soft:
        if x6 is None:
            raise ValueError("the 6-state map needs x6 at every point")
        x6 = np.asarray(x6, float).ravel()
    parts = []
    for s in range(0, len(x3), CHUNK):
        sl = slice(s, s + CHUNK)
        A, B = plane_matrices(spec, x3[sl], x4[sl])
        if spec.soft:
            A, B = augment_grid(A, B, x6[sl], spec.vmax, spec.phi_variant)
        parts.append(evaluate_pairs(spec, A, B))
    if not parts:
        return {k: np.zeros(0) for k in FIELDS}
    return {k: np.concatenate([p[k] for p in parts]) for k in FIELDS}


@dataclass
class MapResult:
    spec: MapSpec
    axes: list[GridAxis]
    data: dict  # FIELDS -> arrays of shape (n3, n4[, n6])
    seconds: float = 0.0
    overlay: dict | None = None
    meta: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(a.n for a in self.axes)

    def counts(self) -> dict:
        """Cells per class (names of :data:`CLASS_NAMES`)."""
        cls = self.data["cls"]
        return {name: int((cls == i).sum()) for i, name in enumerate(CLASS_NAMES)}

    def rank_counts(self) -> dict:
        r, c = np.unique(self.data["rank"], return_counts=True)
        return {int(k): int(v) for k, v in zip(r, c)}

    def summary(self) -> dict:
        n = self.data["rank"].size
        counts = self.counts()
        ratio = self.data["sigma_ratio"]
        return {
            "map": self.spec.describe(), "cells": n, "shape": list(self.shape),
            "grid": {axis_key(a): {"lo": a.lo, "hi": a.hi, "step": a.step}
                     for a in self.axes},
            "full_rank": self.spec.n_states, "rank_counts": self.rank_counts(),
            "classes": counts, "fraction_full": counts["full"] / n if n else 0.0,
            "tolerance_rule": self.spec.tolerance_rule(),
            "relative_tolerance": self.spec.relative_tolerance(),
            "sigma_ratio_range": [float(np.nanmin(ratio)), float(np.nanmax(ratio))]
            if np.isfinite(ratio).any() else None,
            "upright_rank": int(self.data["rank"][self.nearest_origin()]),
            "min_abs_x4_deficient_deg_s": self.min_abs_deficient("x4"),
            "wall_time_s": round(self.seconds, 3),
        }

    def nearest_origin(self) -> tuple[int, ...]:
        """Index of the cell nearest the upright (every mapped state 0)."""
        return tuple(int(np.argmin(np.abs(a.values()))) for a in self.axes)

    def min_abs_deficient(self, name: str) -> float | None:
        """Smallest |value| of one axis over the rank-deficient cells (None: none)."""
        k = [a.name for a in self.axes].index(name)
        bad = self.data["cls"] != FULL
        if not bad.any():
            return None
        v = np.abs(self.axes[k].values())
        shape = [1] * len(self.axes)
        shape[k] = -1
        return float(np.broadcast_to(v.reshape(shape), bad.shape)[bad].min())


def estimate(spec: MapSpec, axes: list[GridAxis]) -> tuple[int, int, float]:
    """(cells, bytes held, seconds) a map would take."""
    cells = int(np.prod([a.n for a in axes], dtype=object))
    r, c = spec.matrix_shape()
    per_cell = SECONDS_PER_CELL * (r * c) / 50.0
    return cells, cells * BYTES_PER_CELL, cells * per_cell


def available_memory() -> int:
    """Bytes of memory available now (Linux /proc/meminfo; else physical memory)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return 4 << 30


def human_bytes(b: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if b < 1024 or unit == "PB":
            return f"{b:.1f} {unit}" if unit != "B" else f"{int(b)} B"
        b /= 1024
    return f"{b:.1f} PB"


def check_size(spec: MapSpec, axes: list[GridAxis], memory: int | None = None,
               fraction: float = 0.5) -> tuple[int, int, float]:
    """Refuse a grid whose results would not fit in ``fraction`` of the free memory."""
    cells, need, secs = estimate(spec, axes)
    memory = available_memory() if memory is None else memory
    if need > fraction * memory:
        dims = " x ".join(str(a.n) for a in axes)
        raise ValueError(
            f"grid too large: {dims} = {cells:.3g} cells would need about "
            f"{human_bytes(need)} of memory ({BYTES_PER_CELL} B per cell; "
            f"{human_bytes(memory)} available, at most half of it is used) and about "
            f"{_duration(secs)}; use fewer points per axis")
    return cells, need, secs


def _duration(s: float) -> str:
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"


def compute_map(spec: MapSpec, axes: list[GridAxis], progress=None) -> MapResult:
    """Evaluate every cell of the grid (x3 [deg], x4 [deg/s][, x6 [V]]), in chunks."""
    import time

    t0 = time.perf_counter()
    if [a.name for a in axes] != (["x3", "x4", "x6"] if spec.dims == 3 else ["x3", "x4"]):
        raise ValueError("axes must be x3, x4 (and x6 for the 6-state system)")
    v3, v4 = (np.radians(a.values()) for a in axes[:2])
    n4 = len(v4)
    n_plane = len(v3) * n4
    shape = tuple(a.n for a in axes)
    data = {k: np.empty(int(np.prod(shape)), dtype=np.int8 if k.startswith(("rank", "cls"))
                        else float) for k in FIELDS}
    x6s = axes[2].values() if spec.dims == 3 else [None]
    done, total = 0, n_plane * len(x6s)
    for s in range(0, n_plane, CHUNK):
        i = np.arange(s, min(s + CHUNK, n_plane))  # cells of the (x3, x4) plane, x4 fastest
        A5, B5 = plane_matrices(spec, v3[i // n4], v4[i % n4])
        for k, v6 in enumerate(x6s):
            if v6 is None:
                A, B = A5, B5
            else:
                A, B = augment_grid(A5, B5, np.full(len(A5), v6), spec.vmax,
                                    spec.phi_variant)
            res = evaluate_pairs(spec, A, B)
            # flat index of (i3, i4, i6) with x6 fastest
            idx = i * len(x6s) + k
            for name in FIELDS:
                data[name][idx] = res[name]
            done += len(A5)
            if progress is not None:
                progress(done, total)
    data = {k: v.reshape(shape) for k, v in data.items()}
    return MapResult(spec, list(axes), data, seconds=time.perf_counter() - t0)


# ------------------------------------------------------------------ trajectories

def locate(result: MapResult, coords: list[np.ndarray]):
    """Nearest grid cell of each sample; (index tuple, inside mask)."""
    idx, inside = [], np.ones(len(coords[0]), dtype=bool)
    for ax, v in zip(result.axes, coords):
        v = np.asarray(v, float)
        if ax.n == 1:
            i = np.zeros(len(v), dtype=np.int64)
            inside &= np.isclose(v, ax.lo)
        else:
            f = (v - ax.lo) / ax.step
            inside &= np.isfinite(f) & (f >= -0.5) & (f <= ax.n - 0.5)
            i = np.clip(np.rint(np.nan_to_num(f)), 0, ax.n - 1).astype(np.int64)
        idx.append(i)
    return tuple(idx), inside


def overlay_stats(result: MapResult, t, x3_deg, x4_deg, x6=None, label: str = "") -> dict:
    """Fraction of a trajectory's samples in rank-deficient cells (and at the samples)."""
    coords = [np.asarray(x3_deg, float), np.asarray(x4_deg, float)]
    if result.spec.dims == 3:
        if x6 is None:
            raise ValueError("the 6-state map needs the trajectory's x6; the trace has none")
        coords.append(np.asarray(x6, float))
    idx, inside = locate(result, coords)
    cls = result.data["cls"][idx]
    deficient = inside & (cls != FULL)
    n_in = int(inside.sum())
    by_class = {name: int((inside & (cls == i)).sum()) for i, name in enumerate(CLASS_NAMES)}
    pts = evaluate_points(result.spec, *coords)
    pts_def = pts["cls"] != FULL
    return {
        "label": label, "samples": len(coords[0]), "inside": n_in,
        "outside": len(coords[0]) - n_in,
        "deficient_cells": int(deficient.sum()),
        "fraction_deficient": (int(deficient.sum()) / n_in) if n_in else float("nan"),
        "cells_by_class": by_class,
        "fraction_deficient_at_samples": float(pts_def.mean()) if len(pts_def) else
        float("nan"),
        "first_deficient_time_s": float(np.asarray(t)[np.argmax(pts_def)])
        if pts_def.any() else None,
        "t": np.asarray(t, float), "coords": coords, "deficient": pts_def,
    }


# ------------------------------------------------------------------ files

def write_map(path, result: MapResult, attrs: dict | None = None) -> Path:
    """Write a map to HDF5 atomically (:mod:`twrctl.io.hdf5.maps`): what was mapped and how,
    the grid, one dataset per field, the overlay; ``attrs`` are added to the file's."""
    from .. import __version__

    spec = result.spec
    head = {
        "twrctl_version": __version__,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(),
        "kind": spec.kind, "system": spec.system, "model_form": spec.form,
        "switch_angle_deg": spec.switch_deg, "n_states": spec.n_states,
        "full_rank": spec.n_states, "description": spec.describe(),
        "tolerance_rule": spec.tolerance_rule(),
        "relative_tolerance": spec.relative_tolerance(),
        "rtol": np.nan if spec.rtol is None else spec.rtol,
        "outputs": json.dumps(None if spec.outputs is None
                              else [i + 1 for i in spec.outputs]),
        "C": spec.C() if spec.kind == "obsv" else np.zeros((0, spec.n_states)),
        "vmax": spec.vmax, "phi_variant": spec.phi_variant,
        "model_constants": spec.const,
        "classes": json.dumps(dict(enumerate(CLASS_NAMES))),
        "class_help": json.dumps(CLASS_HELP),
        "summary": json.dumps(result.summary()),
    }
    return map_h5.write_map(path, {**head, **(attrs or {})},
                            [(a.name, a.values(), a.units, a.text()) for a in result.axes],
                            {k: result.data[k] for k in FIELDS}, result.overlay)


def read_map(path) -> MapResult:
    """Read a map written by :func:`write_map` (the spec's numbers, grid and fields);
    an InputError naming the file when it is not a complete map."""
    f = map_h5.read_map(path, FIELDS)
    try:
        return _map_result(f)
    except (KeyError, ValueError, TypeError, IndexError) as exc:
        raise map_h5.MapFileError(f"{path}: not a complete twrctl map "
                                  f"({type(exc).__name__}: {exc})") from None


def _map_result(f: dict) -> MapResult:
    a = f["attrs"]
    outputs = json.loads(a["outputs"])
    rtol = float(a["rtol"])
    spec = MapSpec(system=str(a["system"]), const=np.asarray(a["model_constants"]),
                   form=str(a["model_form"]), switch_deg=float(a["switch_angle_deg"]),
                   n_states=int(a["n_states"]), kind=str(a["kind"]),
                   outputs=None if outputs is None else tuple(i - 1 for i in outputs),
                   vmax=float(a["vmax"]), phi_variant=str(a["phi_variant"]),
                   rtol=None if math.isnan(rtol) else rtol)
    axes = [GridAxis(name, float(v[0]), float(v[-1]), len(v), units)
            for name, v, units in f["grid"]]
    return MapResult(spec, axes, f["fields"], overlay=f["overlay"], meta=a)


__all__ = ["GridAxis", "MapSpec", "MapResult", "parse_axis", "default_axes", "spec_from_problem",
           "ctrb", "obsv", "svd_rank", "exact_rank", "structural_rank", "augment_grid",
           "compute_map", "evaluate_points", "overlay_stats", "check_size", "write_map", "read_map",
           "CLASS_NAMES"]
