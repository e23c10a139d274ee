"""Exact normal equations of scattered points on a uniform knot grid, and their fast solver.

On one knot span a uniform cubic B-spline is a fixed cubic polynomial of the local coordinate
``s`` in [0, 1), so a point's 16 basis products on its cell are fixed polynomials of ``(s, t)``
and the least-squares normal equations ``(B^T B) c = B^T z`` depend on the points only through 49
moments ``sum s^p t^q`` (p, q <= 6) and 16 moments ``sum z s^p t^q`` (p, q <= 3) per knot cell:
one pass of ``np.bincount`` each, exact (no binning error), whatever the number of points.

The penalised system ``(B^T B + Q(λ)) c = B^T z``, with the sandwich penalty ``Q`` of the grid
solver (``λx Px⊗Gy + λy Gx⊗Py + λx λy Px⊗Py``, ``G`` the axis reference Grams), is solved by
preconditioned conjugate gradients (:class:`PenalisedSolver`). The preconditioner is the same
system for a separable sample density, ``(Gx + λx Px) ⊗ (Gy + λy Py)``: one dense product with each
axis' inverse (exact for a complete grid, nearly so for a line scan or random samples), scaled to the
system's diagonal so that it follows the local sample density (:func:`_density_scaling`). Where the cloud
leaves part of its box empty (a round part, an L, holes), the coefficients no sample reaches are
left out, the penalty keeps only the differences among the others (as at the box's edges), and a
strip of coefficients along that inner boundary, where the separable model is wrong, is solved
exactly (a banded Cholesky factorisation after a reverse Cuthill-McKee ordering, :class:`_StripBand`;
its width :data:`STRIP_WIDTHS`) beside it (additive Schwarz). Several smoothings are solved at once (block
conjugate gradients: one loop, each system leaving it once converged).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from .fit_spline import CUBIC, PENALTY_ORDER, KnotGrid, local_basis

__all__ = [
    "NormalEquations",
    "normal_equations",
    "supported",
    "marginal_gram",
    "RestrictedPenalty",
    "PenalisedSolver",
]

#: b_a(s) b_b(s) = sum_p _PRODUCTS[p, a, b] s^p
_PRODUCTS = np.stack([[np.convolve(CUBIC[a], CUBIC[b]) for b in range(4)] for a in range(4)])
_PRODUCTS = _PRODUCTS.transpose(2, 0, 1)
#: a cell's 16 x 16 block from its 49 moments: L[a, b, c, d] = sum_pq U[p, a, b] U[q, c, d] m[p, q]
_U16 = _PRODUCTS.reshape(7, 16)
#: coefficients of the exactly solved strip along the inner boundary of the active set: the widest whose
#: band (reverse Cuthill-McKee) stays within STRIP_BAND_PER_WIDTH times the width. A round part's ring
#: keeps 28 (half the iterations of 20 there, 81 -> 44 on 1e5 samples); rings that RCM cannot order
#: into a band that narrow (round holes, L corners, small grids, where the wider strip hardly cuts the
#: iterations) keep 20.
STRIP_WIDTHS = (28, 20)
STRIP_BAND_PER_WIDTH = 6.5
#: systems kept between solves: GCV's first scan and its extensions, which the adapted smoothing's
#: candidates share (tens of MB each)
CACHED_SYSTEMS = 6


@dataclass(frozen=True)
class NormalEquations:
    """``B^T B``, ``B^T z`` and ``z^T z`` of points on a :class:`KnotGrid`.

    Attributes
    ----------
    grid : KnotGrid
    counts : (sx, sy) int
        Points per knot cell.
    gram_stencil : (7, 7, m0, m1) float
        ``B^T B`` over the coefficient grid as its stencil-first coupling array: ``[di+3, dj+3, i, j]``
        couples coefficient (i, j) to (i+di, j+dj) (its transpose is :func:`coupling_pattern`'s layout).
    rhs : (m0, m1) float
        ``B^T z``, mm.
    zz : float
        ``z^T z``, mm².
    n : int
    """

    grid: KnotGrid
    counts: np.ndarray
    gram_stencil: np.ndarray
    rhs: np.ndarray
    zz: float
    n: int


def supported(cells: np.ndarray) -> np.ndarray:
    """(m0, m1) bool: the coefficients whose support (4 x 4 knot cells) meets ``cells`` (sx, sy) bool."""
    sx, sy = cells.shape
    out = np.zeros((sx + 3, sy + 3), bool)
    for a in range(4):
        for c in range(4):
            out[a : a + sx, c : c + sy] |= cells
    return out


def coupling_pattern(active: np.ndarray, reach: int = 4):
    """Where the couplings of reach ``reach`` among the ``active`` (m0, m1) bool coefficients land in
    CSR: ``(keep, indices, indptr)``, with ``keep`` (m0, m1, w, w), ``w = 2 reach + 1``, bool selecting
    the entries of a stencil-last coupling array ``S`` (m0, m1, w, w) (``S[i, j, di+r, dj+r]`` couples
    coefficient (i, j) to (i+di, j+dj); a transposed view of a stencil-first one serves) whose both
    ends are active (rows in row-major order, their columns sorted): the CSR data is ``S[keep]``."""
    from numpy.lib.stride_tricks import sliding_window_view

    m0, m1 = active.shape
    w = 2 * reach + 1
    keep = active[:, :, None, None] & sliding_window_view(np.pad(active, reach), (w, w))
    d = np.arange(-reach, reach + 1, dtype=np.int32)
    base = np.arange(m0 * m1, dtype=np.int32).reshape(m0, m1)
    cols = (base[:, :, None, None] + (d[:, None] * m1 + d[None, :]))[keep]
    per_row = keep.reshape(m0 * m1, w * w).sum(axis=1)
    indptr = np.concatenate([[0], np.cumsum(per_row)]).astype(np.int32)
    return keep, cols, indptr


def _stencil_csr(S: np.ndarray, pattern=None):
    """CSR matrix (m0 m1, m0 m1) of a stencil-last coupling array ``S`` (m0, m1, w, w) (see
    :func:`coupling_pattern`; by default every in-range coupling)."""
    import scipy.sparse as sp

    m0, m1, w, _ = S.shape
    keep, cols, indptr = pattern or coupling_pattern(np.ones((m0, m1), bool), (w - 1) // 2)
    return sp.csr_matrix((S[keep], cols, indptr), shape=(m0 * m1,) * 2)


def _rhs(grid: KnotGrid, cid, sp_, tp, z) -> np.ndarray:
    """``B^T z`` (m0, m1) from the points' cells ``cid`` and powers of their local coordinates."""
    sx, sy = grid.spans
    nc = sx * sy
    zmom = np.empty((16, nc))
    for p in range(4):
        zs = z * sp_[p]
        for q in range(4):
            zmom[4 * p + q] = np.bincount(cid, zs * tp[q], minlength=nc)
    Bz = np.einsum("ap,cq,pqn->acn", CUBIC, CUBIC, zmom.reshape(4, 4, nc)).reshape(4, 4, sx, sy)
    rhs = np.zeros(grid.shape)
    for a in range(4):
        for c in range(4):
            rhs[a : a + sx, c : c + sy] += Bz[a, c]
    return rhs


def normal_equations(grid: KnotGrid, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> NormalEquations:
    """The exact normal equations of the points ``(x, y, z)`` (n,) each, mm, on ``grid``."""
    sx, sy = grid.spans
    i, s = grid.locate(x, 0)
    j, t = grid.locate(y, 1)
    cid = i * sy + j
    nc = sx * sy
    sp_ = [np.ones_like(s)]
    tp = [np.ones_like(t)]
    for _ in range(6):
        sp_.append(sp_[-1] * s)
        tp.append(tp[-1] * t)
    mom = np.empty((49, nc))
    for p in range(7):
        for q in range(7):
            mom[7 * p + q] = np.bincount(cid, sp_[p] * tp[q], minlength=nc)
    m0, m1 = grid.shape
    Gs = np.zeros((7, 7, m0, m1))
    mom_pq = mom.reshape(7, 7 * nc)
    for ab in range(16):  # one row (a, b) of the cells' 16 x 16 blocks at a time: small temporaries
        a, b = divmod(ab, 4)
        T = (_U16[:, ab] @ mom_pq).reshape(7, nc)  # sum_p U[p, a, b] m[p, q]
        L = _U16.T @ T  # (16 [c, d], nc)
        for cd in range(16):
            c, d = divmod(cd, 4)
            Gs[b - a + 3, d - c + 3, a : a + sx, c : c + sy] += L[cd].reshape(sx, sy)
    rhs = _rhs(grid, cid, sp_, tp, z)
    counts = np.rint(mom[0]).astype(np.int64).reshape(sx, sy)
    return NormalEquations(grid, counts, Gs, rhs, float(z @ z), len(z))


# -- the penalty ---------------------------------------------------------------------------------
def _along(S, V: np.ndarray, axis: int) -> np.ndarray:
    """The sparse matrix ``S`` (p, m) applied along ``axis`` (1 or 2) of stacked arrays (k, m0, m1)."""
    k, m0, m1 = V.shape
    if axis == 2:
        return np.ascontiguousarray((S @ V.reshape(k * m0, m1).T).T).reshape(k, m0, S.shape[0])
    X = np.ascontiguousarray(V.transpose(1, 0, 2)).reshape(m0, k * m1)
    return np.ascontiguousarray((S @ X).reshape(S.shape[0], k, m1).transpose(1, 0, 2))


def _runs(active: np.ndarray, order: int, axis: int) -> np.ndarray:
    """1 where a difference run of ``order + 1`` coefficients along ``axis`` is all active."""
    from numpy.lib.stride_tricks import sliding_window_view

    return sliding_window_view(active, order + 1, axis=axis).all(axis=-1).astype(float)


class RestrictedPenalty:
    """The sandwich penalty ``λx Px⊗Gy + λy Gx⊗Py + λx λy Px⊗Py`` over the active coefficients.

    ``P = D^T D`` with ``D`` the fourth differences (order ``min(4, m - 1)``); ``Gx``, ``Gy`` the
    reference Grams. Only difference runs wholly inside the active set count, as at the box's
    edges, so coefficients no sample reaches neither take part nor pull on the fit.

    Parameters
    ----------
    gx, gy : (m0, m0), (m1, m1) float
        Banded (half bandwidth 3) reference Grams.
    active : (m0, m1) bool
    """

    def __init__(self, gx: np.ndarray, gy: np.ndarray, active: np.ndarray):
        import scipy.sparse as sp

        self.gx, self.gy = gx, gy
        m0, m1 = active.shape
        self.ox, self.oy = min(PENALTY_ORDER, m0 - 1), min(PENALTY_ORDER, m1 - 1)
        self.Dx = sp.csr_matrix(np.diff(np.eye(m0), n=self.ox, axis=0))
        self.Dy = sp.csr_matrix(np.diff(np.eye(m1), n=self.oy, axis=0))
        self.Px, self.Py = (self.Dx.T @ self.Dx).tocsr(), (self.Dy.T @ self.Dy).tocsr()
        self.Gx, self.Gy = sp.csr_matrix(gx), sp.csr_matrix(gy)
        self.active = active
        self.full = bool(active.all())  # a box: apply() takes the Kronecker products' short way
        self.mx = _runs(active, self.ox, 0)
        self.my = _runs(active, self.oy, 1)
        self.mxy = _runs(self.mx > 0, self.oy, 1)

    def apply(self, V: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The three terms' ``Q_k V`` for coefficient arrays ``V`` (k, m0, m1); ``Q V`` is
        ``λx T1 + λy T2 + λx λy T3``."""
        if self.full:
            A = _along(self.Px, V, 1)
            return _along(self.Gy, A, 2), _along(self.Py, _along(self.Gx, V, 1), 2), _along(self.Py, A, 2)
        W1 = _along(self.Dx, V, 1) * self.mx
        W2 = _along(self.Dy, V, 2) * self.my
        W3 = _along(self.Dy, W1, 2) * self.mxy  # mx is implied by mxy
        T1 = _along(self.Dx.T, _along(self.Gy, W1, 2) * self.mx, 1)
        T2 = _along(self.Dy.T, _along(self.Gx, W2, 1) * self.my, 2)
        T3 = _along(self.Dx.T, _along(self.Dy.T, W3, 2), 1)
        return T1, T2, T3

    def _terms(self):
        """The three terms' stencil-first couplings (9, 9, m0, m1) one at a time, in one buffer (each
        term overwrites the one before; large fresh allocations are slow to fault in): the entry coupling
        (i, j) to (i+di, j+dj) of ``Dx^T M (I⊗Gy) M Dx`` (``M`` the difference runs' weights) is
        ``Gy[j, j+dj] sum_k d_k d_(k+di) M[i-k, j] M[i-k, j+dj]``, a short correlation along x; the
        second term likewise, the third a separable correlation of its runs' weights."""
        act = self.active
        dx = np.diff(np.eye(self.ox + 1), n=self.ox, axis=0)[0]
        dy = np.diff(np.eye(self.oy + 1), n=self.oy, axis=0)[0]
        buf = np.empty((9, 9) + act.shape)
        yield _difference_gram_term(self.mx, self.gy, dx, buf)
        yield _difference_gram_term(self.my.T, self.gx, dy, buf.transpose(1, 0, 3, 2)).transpose(1, 0, 3, 2)
        for j in range(9):
            Y = _spread(self.mxy.T, _tap_products(dy, j - 4), act.shape[1]).T  # along y first: (m0 - ox, m1)
            for i in range(9):
                buf[i, j] = _spread(Y, _tap_products(dx, i - 4), act.shape[0])
        yield buf

    def stencils(self) -> np.ndarray:
        """The three terms' stencil-last coupling arrays (3, m0, m1, 9, 9) among the active
        coefficients (see :func:`coupling_pattern`)."""
        return np.stack([t.transpose(2, 3, 0, 1).copy() for t in self._terms()])

    def csr_data(self, keep: np.ndarray) -> list[np.ndarray]:
        """The three terms' CSR data on the pattern ``keep`` (:func:`coupling_pattern`), one term's
        couplings in memory at a time."""
        return [t.transpose(2, 3, 0, 1)[keep] for t in self._terms()]


def _tap_products(d: np.ndarray, delta: int) -> np.ndarray:
    """``c[k] = d[k] d[k + delta]`` (len(d),), zero where ``k + delta`` is out of range."""
    c = np.zeros(len(d))
    k = np.arange(len(d))
    ok = (k + delta >= 0) & (k + delta < len(d))
    c[ok] = d[k[ok]] * d[k[ok] + delta]
    return c


def _spread(P: np.ndarray, c: np.ndarray, m: int) -> np.ndarray:
    """``F[i] = sum_k c[k] P[i - k]`` (m, ...) along axis 0 of difference-run weights ``P``
    (m - len(c) + 1, ...): the runs' weights back on the coefficients they difference."""
    F = np.zeros((m,) + P.shape[1:])
    n = P.shape[0]
    for k in np.flatnonzero(c):
        F[k : k + n] += c[k] * P
    return F


def _difference_gram_term(mx: np.ndarray, g: np.ndarray, d: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Stencil-first couplings ``out`` (9, 9, m0, m1), overwritten, of ``Dx^T M (I⊗G) M Dx``:
    differences of taps ``d`` along axis 0 weighted by the runs' weights ``mx`` (m0 - len(d) + 1, m1),
    the Gram ``g`` (m1, m1, half bandwidth 3) along axis 1."""
    m0, m1 = out.shape[2:]
    out[...] = 0.0
    o = len(d) - 1
    for dj in range(-min(3, m1 - 1), min(3, m1 - 1) + 1):
        lo, hi = max(0, -dj), m1 - max(0, dj)  # columns j with j + dj in range
        P = np.zeros_like(mx)
        P[:, lo:hi] = mx[:, lo:hi] * mx[:, lo + dj : hi + dj]
        band = np.zeros(m1)
        band[lo:hi] = np.diagonal(g, dj)
        for di in range(-o, o + 1):
            out[di + 4, dj + 4] = _spread(P, _tap_products(d, di), m0) * band
    return out


# -- the solver ----------------------------------------------------------------------------------
def _density_scaling(da: np.ndarray, dx: np.ndarray, dy: np.ndarray, strip: np.ndarray) -> np.ndarray:
    """``s`` (m0, m1) with ``s² = diag(K) / diag(A)``: the separable-density model ``K = Kx ⊗ Ky``
    (diagonals ``dx`` (m0,), ``dy`` (m1,)) scaled to the system ``A`` (diagonal ``da`` (m0, m1)) as
    ``S⁻¹ K S⁻¹``, so that the preconditioner follows the local sample density (random samples vary
    it by tens of per cent from cell to cell; with light smoothing the data terms dominate ``A``): a
    quarter fewer conjugate-gradient iterations there. 1 where ``A`` has no diagonal (inactive) and
    on the ``strip`` (flat indices), which the strip's exact factor preconditions."""
    dk = np.outer(dx, dy)
    ok = da > 0
    s = np.where(ok, np.sqrt(np.maximum(dk, 1e-300) / np.where(ok, da, 1.0)), 1.0)
    if strip.size:
        s.ravel()[strip] = 1.0
    return s


class _StripBand:
    """The strip's system (the rows and columns ``strip`` of the system matrix) as a band: reverse
    Cuthill-McKee orders the strip, a ring some coefficients wide along the outline, into a band a few
    times the ring's width (``bw``), factorised by LAPACK's banded Cholesky with residuals as small as
    SuperLU's general LU (docs/fitting.md has the costs).

    Parameters
    ----------
    indices, indptr : int arrays
        The system matrix's CSR pattern (every smoothing's matrix has it).
    strip : (s,) int
        Flat indices of the strip's coefficients.
    """

    def __init__(self, indices: np.ndarray, indptr: np.ndarray, strip: np.ndarray):
        import scipy.sparse as sp
        from scipy.sparse.csgraph import reverse_cuthill_mckee

        m = len(indptr) - 1
        per_row = np.diff(indptr)[strip]
        # the CSR entries of the strip's rows, without touching the others
        src = np.repeat(indptr[strip] - np.cumsum(per_row) + per_row, per_row) + np.arange(per_row.sum())
        rank = np.full(m, -1, np.int64)
        rank[strip] = np.arange(strip.size)
        ri, ci = np.repeat(np.arange(strip.size), per_row), rank[indices[src]]
        inside = ci >= 0
        ones = np.ones(int(inside.sum()))
        pattern = sp.csr_matrix((ones, (ri[inside], ci[inside])), shape=(strip.size,) * 2)
        perm = reverse_cuthill_mckee(pattern, symmetric_mode=True)
        order = np.empty(strip.size, np.int64)
        order[perm] = np.arange(strip.size)  # a strip position's place in the band
        src, ri, ci = src[inside], order[ri[inside]], order[ci[inside]]
        keep = ri <= ci  # the upper triangle: LAPACK's upper band form
        self.src = src[keep]  # entries of the CSR data
        self.bw = int((ci[keep] - ri[keep]).max()) if keep.any() else 0
        # where they land in LAPACK's upper band form ab (bw + 1, s), stored in Fortran order
        self.at = ci[keep] * (self.bw + 1) + (self.bw + ri[keep] - ci[keep])
        self.perm = perm  # the band's unknowns, as positions in ``strip``
        self.n = strip.size

    def factor(self, data: np.ndarray, out: np.ndarray | None = None) -> _BandSolve:
        """The Cholesky factor of the strip's system of the CSR values ``data``, computed in ``out``
        (bw + 1, s) Fortran-ordered (the storage of a factor no longer needed) if given."""
        from scipy.linalg.lapack import dpbtrf

        if out is None:
            out = np.zeros((self.bw + 1, self.n), order="F")
        else:
            out.fill(0.0)
        out.T.reshape(-1)[self.at] = data[self.src]
        cb, info = dpbtrf(out, lower=0, overwrite_ab=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"the strip's system is not positive definite (info {info})")
        return _BandSolve(cb, self)


class _BandSolve:
    """``solve(b)``: the strip's system solved for ``b`` (s,) given in the order of ``strip``."""

    def __init__(self, cb: np.ndarray, band: _StripBand):
        self.cb, self.perm = cb, band.perm

    def solve(self, b: np.ndarray) -> np.ndarray:
        from scipy.linalg.lapack import dpbtrs

        out = np.empty_like(b)
        out[self.perm] = dpbtrs(self.cb, b[self.perm])[0]
        return out


def _spd_inverse(K: np.ndarray) -> np.ndarray:
    """The inverse of a symmetric positive definite ``K`` (m, m) from its Cholesky factor, exactly
    symmetric (a preconditioner of conjugate gradients must be)."""
    from scipy.linalg.lapack import dpotrf, dpotri

    c, info = dpotrf(K, lower=0, clean=1)
    if info == 0:
        c, info = dpotri(c, lower=0)
    if info != 0:
        raise np.linalg.LinAlgError(f"the separable-density system is not positive definite (info {info})")
    upper = np.triu(c)
    return upper + np.triu(upper, 1).T


class _Factors(NamedTuple):
    """One smoothing's system and preconditioner parts."""

    A: Any  # the system matrix (CSR, m x m)
    kx_inv: np.ndarray  # (m0, m0): inverse of the separable-density system's x axis, Gx + λx Px
    ky_inv: np.ndarray  # (m1, m1)
    band: _BandSolve | None  # the strip's exact solve (an outline), or None (a box)
    scale: np.ndarray  # (m0, m1): the density scaling s (:func:`_density_scaling`)
    scale_active: np.ndarray  # (m0, m1): s, zero on inactive coefficients


class PenalisedSolver:
    """Solves ``(B^T B + Q(λ)) c = r`` over the active coefficients for several λ at once.

    Parameters
    ----------
    eqs : NormalEquations
    penalty : RestrictedPenalty
    scales : (2,) float
        ``λ = μ · scale`` per axis (:attr:`freeseg_cad.fit_spline.AxisSmoother.scale`).
    """

    def __init__(self, eqs: NormalEquations, penalty: RestrictedPenalty, scales: tuple[float, float]):
        import scipy.sparse as sp
        from scipy.ndimage import binary_dilation

        self.eqs, self.pen, self.scales = eqs, penalty, scales
        self.shape = eqs.grid.shape
        self.mask = penalty.active.astype(float)
        self._cache: dict = {}
        self._spare: list[np.ndarray] = []  # CSR data arrays of dropped systems, reused
        self._spare_band: list[np.ndarray] = []  # and their strips' factors
        # B^T B and the three penalty terms on one sparsity pattern (the 9 x 9 stencil): the system
        # matrix of a λ is one linear combination of their data
        keep, indices, indptr = coupling_pattern(penalty.active)
        m = self.shape[0] * self.shape[1]
        gram = np.zeros(len(indices))  # B^T B reaches 3 coefficients: the inner 7 x 7 of the pattern's 9 x 9
        inner = np.zeros((9, 9), bool)
        inner[1:8, 1:8] = True
        gs = eqs.gram_stencil.transpose(2, 3, 0, 1)  # stencil-last view
        gram[np.broadcast_to(inner, keep.shape)[keep]] = gs[keep[:, :, 1:8, 1:8]]
        self.gram = sp.csr_matrix((gram, indices, indptr), shape=(m, m))
        self._indices, self._indptr = indices, indptr
        self._data = [gram] + penalty.csr_data(keep)
        self._scale = float(np.abs(self._data[0]).max() + np.abs(self._data[1]).max() + 1e-300)
        self.strip = np.zeros(0, np.int64)
        self.strip_width = 0
        if not penalty.full:
            for width in STRIP_WIDTHS:
                near = binary_dilation(~penalty.active, iterations=width, border_value=0)
                self.strip = np.flatnonzero((near & penalty.active).ravel())
                self._band = _StripBand(self._indices, self._indptr, self.strip)
                if self._band.bw <= STRIP_BAND_PER_WIDTH * width:
                    break
            self.strip_width = width
        self.iterations: list[int] = []

    def lambdas(self, mu: tuple[float, float]) -> tuple[float, float]:
        return mu[0] * self.scales[0], mu[1] * self.scales[1]

    def matrix(self, mu: tuple[float, float]):
        """The system matrix ``B^T B + Q(λ)`` (CSR, m x m; zero rows and columns where inactive), a
        copy of the solver's own (whose storage is reused for the next smoothings)."""
        return self._factors(mu).A.copy()

    def _factors(self, mu: tuple[float, float]) -> _Factors:
        """The system and its preconditioner's parts for one μ (cached, :meth:`_make_room`)."""
        key = (float(mu[0]), float(mu[1]))
        if key in self._cache:
            return self._cache[key]
        import scipy.sparse as sp
        from scipy.linalg.blas import daxpy as axpy  # in place, no temporaries of the matrix's size

        lx, ly = self.lambdas(mu)
        g, q1, q2, q3 = self._data
        m = self.shape[0] * self.shape[1]
        data = self._spare.pop() if self._spare else np.empty_like(g)  # no fresh pages to fault in
        np.copyto(data, g)
        data = axpy(q1, data, a=lx)
        data = axpy(q2, data, a=ly)
        data = axpy(q3, data, a=lx * ly)
        A = sp.csr_matrix((data, self._indices, self._indptr), shape=(m, m))
        pen = self.pen
        kx, ky = pen.gx + lx * pen.Px.toarray(), pen.gy + ly * pen.Py.toarray()
        band = None
        if self.strip.size:
            band = self._band.factor(data, self._spare_band.pop() if self._spare_band else None)
        sc = _density_scaling(A.diagonal().reshape(self.shape), np.diagonal(kx), np.diagonal(ky), self.strip)
        self._cache[key] = _Factors(A, _spd_inverse(kx), _spd_inverse(ky), band, sc, sc * self.mask)
        return self._cache[key]

    def _make_room(self, mus: list[tuple[float, float]]) -> None:
        """Drops the least recently used systems of other smoothings than ``mus`` while more than
        ``CACHED_SYSTEMS`` would be kept, their storage kept for reuse."""
        keys = {(float(a), float(b)) for a, b in mus}
        for key in [k for k in self._cache if k in keys]:
            self._cache[key] = self._cache.pop(key)  # the most recently used last
        new = len(keys - self._cache.keys())
        for key in [k for k in self._cache if k not in keys]:
            if len(self._cache) + new <= CACHED_SYSTEMS:
                break
            f = self._cache.pop(key)
            self._spare.append(f.A.data)
            if f.band is not None:
                self._spare_band.append(f.band.cb)

    def apply(self, V: np.ndarray, facs: list) -> np.ndarray:
        """``A V`` for stacked coefficient arrays (k, m0, m1), system ``k`` that of ``facs[k]``."""
        out = np.empty_like(V)
        for k, f in enumerate(facs):
            out[k] = (f.A @ V[k].ravel()).reshape(self.shape)
        return out

    def precondition(self, R: np.ndarray, facs: list) -> np.ndarray:
        """The preconditioner applied to residuals (k, m0, m1): the scaled separable-density system
        ``S⁻¹ (Kx ⊗ Ky) S⁻¹`` solved as two products with the axes' inverses (dense, a few hundred
        wide: a matrix product each way costs half of two banded solves per column), plus the strip's
        exact solve."""
        out = np.empty_like(R)
        for k, f in enumerate(facs):
            Y = f.kx_inv @ (R[k] * f.scale) @ f.ky_inv
            Y *= f.scale_active
            if f.band is not None:
                Y.ravel()[self.strip] += f.band.solve(R[k].ravel()[self.strip])
            out[k] = Y
        return out

    def solve(
        self,
        mus: list[tuple[float, float]],
        R: np.ndarray,
        *,
        x0: np.ndarray | None = None,
        tol: float = 1e-9,
        max_iter: int = 2000,
    ) -> np.ndarray:
        """Coefficients (k, m0, m1) solving the system at each ``mus[k]`` for right-hand sides ``R``
        (k, m0, m1) (relative residual under ``tol``, or ``max_iter`` iterations); zero on inactive
        coefficients. Block conjugate gradients: the systems share one loop, and each leaves the
        block once converged."""
        self._make_room(mus)
        facs = [self._factors(mu) for mu in mus]
        B = R * self.mask
        X = self.precondition(B, facs) if x0 is None else np.array(x0, float) * self.mask
        Rr = B - self.apply(X, facs)
        bn = np.sqrt(np.einsum("kij,kij->k", B, B))
        bn[bn == 0] = 1.0
        live = np.flatnonzero(np.sqrt(np.einsum("kij,kij->k", Rr, Rr)) > tol * bn)
        Z = self.precondition(Rr[live], [facs[k] for k in live])
        P = Z.copy()
        rz = np.einsum("kij,kij->k", Rr[live], Z)
        its = 0
        while live.size and its < max_iter:
            its += 1
            AP = self.apply(P, [facs[k] for k in live])
            pap = np.einsum("kij,kij->k", P, AP)
            ok = pap > 1e-30 * np.einsum("kij,kij->k", P, P) * self._scale  # else: no curvature left
            alpha = np.where(ok, rz / np.where(ok, pap, 1.0), 0.0)
            X[live] += alpha[:, None, None] * P
            Rl = Rr[live] - alpha[:, None, None] * AP
            Rr[live] = Rl
            keep = ok & (np.sqrt(np.einsum("kij,kij->k", Rl, Rl)) > tol * bn[live])
            if not keep.all():
                live, P, Rl, rz = live[keep], P[keep], Rl[keep], rz[keep]
                if not live.size:
                    break
            Z = self.precondition(Rl, [facs[k] for k in live])
            rz_new = np.einsum("kij,kij->k", Rl, Z)
            P = Z + (rz_new / rz)[:, None, None] * P
            rz = rz_new
        self.iterations.append(its)
        return X


def marginal_gram(grid: KnotGrid, c: np.ndarray, axis: int, weights: np.ndarray) -> np.ndarray:
    """``sum_i w_i b(c_i) b(c_i)^T`` of one axis' basis at the samples' coordinates ``c`` (n,) mm with
    weights ``w`` (n,): (m, m), half bandwidth 3."""
    i, s = grid.locate(c, axis)
    b = local_basis(s)
    m = grid.spans[axis] + 3
    G = np.zeros((m, m))
    for a in range(4):
        for d in range(a, 4):
            v = np.bincount(i + a, weights * b[a] * b[d], minlength=m)[: m - d + a]
            idx = np.arange(m - (d - a))
            G[idx, idx + d - a] += v
            if d != a:
                G[idx + d - a, idx] += v
    return G
