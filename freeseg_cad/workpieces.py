"""Parametric test workpieces with exact heights, derivatives and curvatures.

Each workpiece is a height field ``z = f(x, y)`` over ``[0, size] x [0, size]`` (mm), a sum of
terms ``P(x, y) * exp(q(x, y))`` with polynomials ``P`` and quadratic ``q``, differentiated
exactly. Their K and H are the truth of the tests (``tests/test_curvature.py``) and of
``check_outdir.py classify``. Shapes are defined for a 100 mm part and scaled uniformly: a part
of size S has the same shape, with curvatures times ``100 / S``.

Workpieces
----------
peaks
    MATLAB's ``peaks`` (three Gaussians times polynomials) over ``[-3, 3]^2``, 2.5 mm a unit.
saddle
    A hyperbolic paraboloid (principal radii ±60 mm at the centre) with a gentle tilt.
bumps
    Gaussian bumps and dimples on a flat plate: convex tops, concave dimples, saddle rings,
    planar plate.
paper
    Stands in for the paper's sample (section 6): a convex dome (R 150 mm) with bumps and pits;
    the sharpest pit has a minimum concave radius of about 1.5 mm and the saddle ring around it
    a minimum (concave-side) radius of about 2.5 mm, the paper's 1.4552 and 2.5091 mm.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.polynomial import polynomial as npoly

from .curvature import Curvature, classify, curvature_from_derivatives, planar_curvature
from .errors import InputError

__all__ = ["Term", "Workpiece", "WORKPIECES", "workpiece", "sample_points"]


def _poly(coeffs: dict[tuple[int, int], float]) -> np.ndarray:
    deg = max(max(i for i, _ in coeffs), max(j for _, j in coeffs))
    c = np.zeros((deg + 1, deg + 1))
    for (i, j), val in coeffs.items():
        c[i, j] = val
    return c


def _shift(c: np.ndarray, x0: float, y0: float) -> np.ndarray:
    """Coefficients of ``p(x - x0, y - y0)`` in powers of x and y."""
    n = c.shape[0]
    out = np.zeros_like(c)
    from math import comb

    for i in range(n):
        for j in range(n):
            if c[i, j] == 0:
                continue
            for a in range(i + 1):
                for b in range(j + 1):
                    out[a, b] += c[i, j] * comb(i, a) * comb(j, b) * (-x0) ** (i - a) * (-y0) ** (j - b)
    return out


@dataclass(frozen=True)
class Term:
    """``P(x, y) * exp(q(x, y))``; ``P`` and ``q`` as 2D power-series coefficient arrays."""

    P: np.ndarray
    q: np.ndarray = field(default_factory=lambda: np.zeros((1, 1)))

    def derivatives(self, x: np.ndarray, y: np.ndarray) -> dict:
        """f, fx, fy, fxx, fxy, fyy at (x, y)."""
        def ev(c, dx=0, dy=0):
            if dx:
                c = npoly.polyder(c, dx, axis=0)
            if dy:
                c = npoly.polyder(c, dy, axis=1)
            return npoly.polyval2d(x, y, c)

        g = np.exp(ev(self.q))
        qx, qy = ev(self.q, 1), ev(self.q, 0, 1)
        gx, gy = qx * g, qy * g
        gxx = (ev(self.q, 2) + qx * qx) * g
        gyy = (ev(self.q, 0, 2) + qy * qy) * g
        gxy = (ev(self.q, 1, 1) + qx * qy) * g
        P, Px, Py = ev(self.P), ev(self.P, 1), ev(self.P, 0, 1)
        Pxx, Pyy, Pxy = ev(self.P, 2), ev(self.P, 0, 2), ev(self.P, 1, 1)
        return {
            "f": P * g,
            "fx": Px * g + P * gx,
            "fy": Py * g + P * gy,
            "fxx": Pxx * g + 2 * Px * gx + P * gxx,
            "fyy": Pyy * g + 2 * Py * gy + P * gyy,
            "fxy": Pxy * g + Px * gy + Py * gx + P * gxy,
        }


def gaussian(cx: float, cy: float, amp: float, sigma: float) -> Term:
    """``amp * exp(-((x-cx)^2 + (y-cy)^2) / (2 sigma^2))``."""
    a = 1.0 / (2 * sigma * sigma)
    q = _shift(_poly({(2, 0): -a, (0, 2): -a}), cx, cy)
    return Term(_poly({(0, 0): amp}), q)


def polynomial(coeffs: dict[tuple[int, int], float], x0: float = 0.0, y0: float = 0.0) -> Term:
    """A polynomial in ``(x - x0, y - y0)``."""
    return Term(_shift(_poly(coeffs), x0, y0))


def local_saddle(cx: float, cy: float, c: float, sigma: float) -> Term:
    """``c ((x-cx)^2 - (y-cy)^2) exp(-r^2 / (2 sigma^2))``: principal curvatures ±2c at the centre."""
    return Term(_shift(_poly({(2, 0): c, (0, 2): -c}), cx, cy), gaussian(cx, cy, 1.0, sigma).q)


def _peaks() -> tuple[Term, ...]:
    # X = (x - 50) * s, Y = (y - 50) * s with s = 3/50; z = A * peaks(X, Y)
    s, A = 3.0 / 50.0, 2.5

    def scaled(P: dict, q: dict) -> Term:
        Pc = _poly({k: A * v * s ** (k[0] + k[1]) for k, v in P.items()})
        qc = _poly({k: v * s ** (k[0] + k[1]) for k, v in q.items()})
        return Term(_shift(Pc, 50, 50), _shift(qc, 50, 50))

    # 3 (1 - X)^2 exp(-X^2 - (Y + 1)^2); (Y+1)^2 = Y^2 + 2Y + 1 (in scaled units)
    t1 = Term(
        _shift(_poly({(0, 0): 3 * A, (1, 0): -6 * A * s, (2, 0): 3 * A * s * s}), 50, 50),
        _shift(_poly({(2, 0): -s * s, (0, 2): -s * s, (0, 1): -2 * s, (0, 0): -1.0}), 50, 50),
    )
    t2 = scaled({(1, 0): -2.0, (3, 0): 10.0, (0, 5): 10.0}, {(2, 0): -1.0, (0, 2): -1.0})
    t3 = Term(
        _shift(_poly({(0, 0): -A / 3}), 50, 50),
        _shift(_poly({(2, 0): -s * s, (1, 0): -2 * s, (0, 0): -1.0, (0, 2): -s * s}), 50, 50),
    )
    return (t1, t2, t3)


_DEFS: dict[str, tuple[Term, ...]] = {
    "peaks": _peaks(),
    "saddle": (polynomial({(2, 0): 1 / 120, (0, 2): -1 / 120, (1, 0): 0.05, (0, 1): 0.02}, 50, 50),),
    "bumps": (
        gaussian(30, 30, 6.0, 9.0),
        gaussian(70, 65, 4.0, 7.0),
        gaussian(68, 28, -4.0, 8.0),
        gaussian(30, 72, -3.0, 6.5),
    ),
    "paper": (
        polynomial({(2, 0): -1 / 300, (0, 2): -1 / 300}, 50, 50),
        gaussian(28, 30, 7.0, 11.0),
        gaussian(72, 70, 5.0, 10.0),
        gaussian(70, 28, -5.5, 12.0),
        gaussian(30, 72, -6.1, 3.0),  # the sharp pit: min concave radius ~1.50 mm
        local_saddle(50, 50, 0.2, 5.0),  # a sharp saddle: min saddle radius ~2.52 mm
    ),
}


@dataclass(frozen=True)
class Workpiece:
    """A named parametric surface over ``[0, size_mm]^2``."""

    name: str
    size_mm: float = 100.0

    @property
    def terms(self) -> tuple[Term, ...]:
        return _DEFS[self.name]

    def derivatives(self, x: np.ndarray, y: np.ndarray) -> dict:
        """Exact f, fx, fy, fxx, fxy, fyy (mm and 1/mm) at (x, y) mm."""
        k = 100.0 / self.size_mm
        X, Y = np.asarray(x, float) * k, np.asarray(y, float) * k
        acc = {key: np.zeros(np.broadcast(X, Y).shape) for key in ("f", "fx", "fy", "fxx", "fxy", "fyy")}
        for t in self.terms:
            for key, val in t.derivatives(X, Y).items():
                acc[key] += val
        acc["f"] /= k
        for key in ("fxx", "fxy", "fyy"):
            acc[key] *= k
        return acc

    def height(self, x, y) -> np.ndarray:
        return self.derivatives(x, y)["f"]

    def curvature(self, x, y) -> Curvature:
        """Exact K, H, k1, k2 of the graph surface at (x, y)."""
        d = self.derivatives(np.ravel(x), np.ravel(y))
        n = d["f"].size
        one, zero = np.ones(n), np.zeros(n)
        return curvature_from_derivatives(
            {
                "Su": np.column_stack([one, zero, d["fx"]]),
                "Sv": np.column_stack([zero, one, d["fy"]]),
                "Suu": np.column_stack([zero, zero, d["fxx"]]),
                "Suv": np.column_stack([zero, zero, d["fxy"]]),
                "Svv": np.column_stack([zero, zero, d["fyy"]]),
            }
        )

    def kinds(self, x, y) -> np.ndarray:
        """Exact kind code per point with the project's planar tolerance (0, 1, 2)."""
        return classify(self.curvature(x, y), planar_k=planar_curvature(self.size_mm * np.sqrt(2)))


WORKPIECES = tuple(_DEFS)


def workpiece(name: str, size_mm: float = 100.0) -> Workpiece:
    """The workpiece called ``name`` (one of :data:`WORKPIECES`)."""
    if name not in _DEFS:
        raise InputError(f"unknown workpiece {name!r}: choose one of {', '.join(WORKPIECES)}")
    if not (np.isfinite(size_mm) and 1.0 <= size_mm <= 10_000.0):
        raise InputError(f"--size-mm {size_mm} is out of range: give 1 to 10000 mm")
    return Workpiece(name, float(size_mm))


def sample_points(
    wp: Workpiece,
    *,
    pitch_mm: float | None = None,
    noise_mm: float = 0.0035,
    seed: int = 0,
    scattered: bool = False,
    n_points: int | None = None,
    origin_mm: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """A CMM-style cloud of the workpiece.

    Parameters
    ----------
    pitch_mm : float, optional
        Grid pitch (default 1 mm, or ``size / 100`` for parts under 100 mm).
    noise_mm : float
        Standard deviation of Gaussian z noise (the paper's probe: 3.5 µm).
    scattered : bool
        Uniformly random (x, y) instead of a grid; ``n_points`` of them (default: as many as the
        grid would have).
    origin_mm : (3,) float
        Offset added to the points (CMM clouds sit at machine offsets).

    Returns
    -------
    (n, 3) float
    """
    rng = np.random.default_rng(seed)
    s = wp.size_mm
    if pitch_mm is None:
        pitch_mm = min(1.0, s / 100.0)
    if not (np.isfinite(pitch_mm) and 0 < pitch_mm <= s / 4):
        raise InputError(f"--pitch-mm {pitch_mm} is out of range: give more than 0 and at most size/4")
    m = int(round(s / pitch_mm)) + 1
    if m * m > 25_000_000:
        raise InputError(f"--pitch-mm {pitch_mm} would make {m * m} points: at most 25e6")
    if scattered:
        n = n_points or m * m
        x, y = rng.uniform(0, s, n), rng.uniform(0, s, n)
    else:
        g = np.linspace(0.0, s, m)
        X, Y = np.meshgrid(g, g, indexing="ij")
        x, y = X.ravel(), Y.ravel()
    z = wp.height(x, y) + rng.normal(0.0, noise_mm, x.size) if noise_mm > 0 else wp.height(x, y)
    return np.column_stack([x, y, z]) + np.asarray(origin_mm, float)
