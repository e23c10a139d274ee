"""Parametric test workpieces with exact heights, derivatives and curvatures.

Each workpiece is a height field ``z = f(x, y)`` over ``[0, size] x [0, size]`` (mm), a sum of
terms ``P(x, y) * exp(q(x, y))`` with polynomials ``P`` and quadratic ``q``, differentiated
exactly. Their K and H are the truth of the tests (``tests/test_curvature.py``) and of
``freeseg check --truth`` (the file ``freeseg workpiece --truth`` writes). Shapes are defined for a
100 mm part and scaled uniformly: a part of size S has the same shape, with curvatures times
``100 / S``.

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

__all__ = [
    "Term",
    "Workpiece",
    "WORKPIECES",
    "workpiece",
    "PATTERNS",
    "OUTLINES",
    "PartOutline",
    "workpiece_outline",
    "exact_surface_area_mm2",
    "sample_points",
]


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


# --- outlines -------------------------------------------------------------------------------------

OUTLINES = ("square", "disc", "L", "holes")
PATTERNS = ("grid", "rings", "lines", "scattered")

# Round holes of the "holes" plate as fractions of the size: (centre x, centre y, diameter). The
# first is the 24 mm through-hole on a 100 mm plate; the second, smaller one keeps a test
# honest about more than one hole. Both stay clear of the paper part's sharp pit and saddle.
_HOLES = ((0.66, 0.40, 0.24), (0.24, 0.58, 0.10))
CIRCLE_QUAD_SEGS = 256  # a circle's polygon has 4 * 256 vertices: its area is 6e-6 relative short


@dataclass(frozen=True)
class PartOutline:
    """The exact xy outline of a parametric part on the ``[0, size_mm]^2`` square.

    The part is a union of axis-aligned rectangles (``rects``) or one disc (``disc``), minus round
    ``holes``. ``square`` is the whole square, ``disc`` the inscribed disc (a 100 mm round mirror
    on the 100 mm square), ``L`` the square without its top-right quarter, ``holes`` the square
    with the through-holes of ``_HOLES`` (a 24 mm one and a 10 mm one on a 100 mm plate).

    Attributes
    ----------
    name : str
        One of :data:`OUTLINES`.
    size_mm : float
    rects : tuple of (x0, x1, y0, y1)
        Rectangles (mm) whose union is the outer part (empty for a disc); they do not overlap.
    disc : (cx, cy, r) or None
        The outer disc (mm), for ``disc``.
    holes : tuple of (cx, cy, r)
        Round holes (mm), inside the outer part and apart from one another.
    """

    name: str
    size_mm: float
    rects: tuple[tuple[float, float, float, float], ...]
    disc: tuple[float, float, float] | None
    holes: tuple[tuple[float, float, float], ...]

    @property
    def area_xy_mm2(self) -> float:
        """The exact plan area (mm², circles as circles)."""
        a = sum((x1 - x0) * (y1 - y0) for x0, x1, y0, y1 in self.rects)
        if self.disc is not None:
            a += np.pi * self.disc[2] ** 2
        return float(a - sum(np.pi * r * r for _, _, r in self.holes))

    @property
    def polygon(self):
        """The outline as a shapely Polygon (mm): exact for straight edges; circles as inscribed
        ``4 * CIRCLE_QUAD_SEGS``-gons (area 6e-6 relative short of the circle's)."""
        import shapely
        from shapely.geometry import Point, box

        if self.disc is not None:
            outer = Point(self.disc[:2]).buffer(self.disc[2], quad_segs=CIRCLE_QUAD_SEGS)
        else:
            outer = shapely.union_all([box(x0, y0, x1, y1) for x0, x1, y0, y1 in self.rects])
        for cx, cy, r in self.holes:
            outer = outer.difference(Point(cx, cy).buffer(r, quad_segs=CIRCLE_QUAD_SEGS))
        return shapely.normalize(outer)

    def contains(self, x, y) -> np.ndarray:
        """True where (x, y) mm lies on the part, its boundary included (circles exact).

        Parameters
        ----------
        x, y : (n,) float, mm

        Returns
        -------
        (n,) bool
        """
        x, y = np.asarray(x, float), np.asarray(y, float)
        if self.disc is not None:
            cx, cy, r = self.disc
            inside = (x - cx) ** 2 + (y - cy) ** 2 <= r * r
        else:
            inside = np.zeros(np.broadcast(x, y).shape, bool)
            for x0, x1, y0, y1 in self.rects:
                inside |= (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
        for cx, cy, r in self.holes:
            inside &= (x - cx) ** 2 + (y - cy) ** 2 >= r * r
        return inside


def workpiece_outline(
    wp: Workpiece | str, outline: str = "square", *, size_mm: float | None = None
) -> PartOutline:
    """The exact outline ``outline`` (one of :data:`OUTLINES`) of a part of ``wp``'s size.

    Parameters
    ----------
    wp : Workpiece or str
        A workpiece (its ``size_mm`` is used) or a workpiece name (then ``size_mm``, default 100).
    outline : str
        ``square``, ``disc``, ``L`` or ``holes``.
    size_mm : float, optional
        The part's size when ``wp`` is a name.
    """
    if isinstance(wp, str):
        wp = workpiece(wp, 100.0 if size_mm is None else size_mm)
    s = wp.size_mm
    if outline == "square":
        return PartOutline("square", s, ((0.0, s, 0.0, s),), None, ())
    if outline == "disc":
        return PartOutline("disc", s, (), (s / 2, s / 2, s / 2), ())
    if outline == "L":
        return PartOutline("L", s, ((0.0, s, 0.0, s / 2), (0.0, s / 2, s / 2, s)), None, ())
    if outline == "holes":
        holes = tuple((cx * s, cy * s, d * s / 2) for cx, cy, d in _HOLES)
        return PartOutline("holes", s, ((0.0, s, 0.0, s),), None, holes)
    raise InputError(f"unknown outline {outline!r}: choose one of {', '.join(OUTLINES)}")


def _gauss_nodes(a: float, b: float, panels: int, order: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Composite Gauss-Legendre nodes and weights on [a, b]."""
    t, w = np.polynomial.legendre.leggauss(order)
    edges = np.linspace(a, b, panels + 1)
    h = np.diff(edges)[:, None] / 2
    mid = (edges[:-1] + edges[1:])[:, None] / 2
    return (mid + h * t).ravel(), (h * w).ravel()


def _area_density(wp, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    d = wp.derivatives(x, y)
    return np.sqrt(1.0 + d["fx"] ** 2 + d["fy"] ** 2)


def _rect_surface(wp, x0, x1, y0, y1, panel_mm: float) -> float:
    xs, wx = _gauss_nodes(x0, x1, max(1, int(np.ceil((x1 - x0) / panel_mm))))
    ys, wy = _gauss_nodes(y0, y1, max(1, int(np.ceil((y1 - y0) / panel_mm))))
    total = 0.0
    for i in range(0, xs.size, 256):  # strips of x keep the temporaries small
        X, Y = np.meshgrid(xs[i : i + 256], ys, indexing="ij")
        total += float(wx[i : i + 256] @ _area_density(wp, X, Y) @ wy)
    return total


def _disc_surface(wp, cx, cy, r, panel_mm: float, n_theta: int) -> float:
    # polar: Gauss-Legendre in r, the trapezoid rule in theta (spectral for a periodic integrand)
    rs, wr = _gauss_nodes(0.0, r, max(1, int(np.ceil(r / panel_mm))))
    th = np.arange(n_theta) * (2 * np.pi / n_theta)
    R, T = np.meshgrid(rs, th, indexing="ij")
    dens = _area_density(wp, cx + R * np.cos(T), cy + R * np.sin(T))
    return float((wr * rs) @ dens.sum(axis=1) * (2 * np.pi / n_theta))


def exact_surface_area_mm2(
    wp, outline: PartOutline, *, panel_mm: float | None = None, n_theta: int = 2048
) -> float:
    """The surface area (mm²) of the exact surface over the outline: the integral of
    ``sqrt(1 + fx^2 + fy^2)`` by composite Gauss-Legendre quadrature (8 nodes a panel; polar
    coordinates on discs), so circles are circles.

    Parameters
    ----------
    wp : Workpiece, or any object with ``derivatives(x, y) -> {"fx", "fy", ...}``
    outline : PartOutline
    panel_mm : float, optional
        The panel width (default ``size / 100``); halving it changes the paper part's area by
        under 1e-10 relative (``tests/test_workpieces.py``).
    n_theta : int
        Angles of the polar rule on discs.
    """
    panel = outline.size_mm / 100.0 if panel_mm is None else float(panel_mm)
    total = sum(_rect_surface(wp, *rc, panel) for rc in outline.rects)
    if outline.disc is not None:
        total += _disc_surface(wp, *outline.disc, panel, n_theta)
    for cx, cy, r in outline.holes:
        total -= _disc_surface(wp, cx, cy, r, panel, n_theta)
    return float(total)


# --- measuring patterns ---------------------------------------------------------------------------

_GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))
MAX_POINTS = 25_000_000


def _pattern_spacing(pattern: str, s: float, pitch_mm: float | None, along_mm: float | None):
    """(pitch, along) with the pattern's defaults, checked."""
    unit = min(1.0, s / 100.0)
    if pitch_mm is None:
        pitch_mm = {"grid": unit, "scattered": unit, "rings": 0.5 * unit, "lines": 0.5 * unit}[pattern]
    if not (np.isfinite(pitch_mm) and 0 < pitch_mm <= s / 4):
        raise InputError(f"--pitch-mm {pitch_mm} is out of range: give more than 0 and at most size/4")
    if along_mm is None:
        along_mm = pitch_mm / 10.0 if pattern == "lines" else pitch_mm
    if not (np.isfinite(along_mm) and 0 < along_mm <= s / 4):
        raise InputError(f"--along-mm {along_mm} is out of range: give more than 0 and at most size/4")
    return float(pitch_mm), float(along_mm)


def _check_count(n: float, what: str) -> None:
    if n > MAX_POINTS:
        raise InputError(
            f"{what} would make about {int(n)} points: at most {MAX_POINTS:.0e}; give a coarser spacing"
        )


def _rings_xy(s: float, spacing: float, along: float):
    """Concentric rings about the square's centre, ``(i + 1/2) * spacing`` in radius (the outer ring
    of the inscribed disc half a spacing inside its edge), ``along`` apart on each ring, each ring
    turned by the golden angle from the last (no radial seam of points)."""
    c = s / 2
    radii = (np.arange(int(np.ceil(c * np.sqrt(2) / spacing))) + 0.5) * spacing
    counts = np.maximum(3, np.round(2 * np.pi * radii / along)).astype(int)
    _check_count(counts.sum(), "the ring pattern")
    ring = np.repeat(np.arange(radii.size), counts)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    k = np.arange(ring.size) - start[ring]
    theta = ring * _GOLDEN_ANGLE + 2 * np.pi * k / counts[ring]
    return c + radii[ring] * np.cos(theta), c + radii[ring] * np.sin(theta)


def _lines_xy(s: float, spacing: float, along: float, jitter: float, rng):
    """Laser lines along x, ``spacing`` apart in y (``(j + 1/2) * spacing``, each line off by
    N(0, jitter)), samples ``along`` apart on each (``(i + 1/2) * along``); every sample off by
    N(0, jitter / 10) in x and y."""
    nl, na = int(round(s / spacing)), int(round(s / along))
    _check_count(nl * na, "the line pattern")
    y_line = (np.arange(nl) + 0.5) * spacing + (rng.normal(0.0, jitter, nl) if jitter > 0 else 0.0)
    x_along = (np.arange(na) + 0.5) * along
    X, Y = np.meshgrid(x_along, y_line)  # line by line, as the scanner delivers them
    x, y = X.ravel(), Y.ravel()
    if jitter > 0:
        x = x + rng.normal(0.0, jitter / 10, x.size)
        y = y + rng.normal(0.0, jitter / 10, y.size)
    return x, y


def _scattered_xy(part: PartOutline, n: int, rng):
    """``n`` uniform random points on the part (rejection from the square; the square itself draws
    x then y, as before outlines existed)."""
    s = part.size_mm
    x, y = rng.uniform(0, s, n), rng.uniform(0, s, n)
    if part.name == "square":
        return x, y
    keep = part.contains(x, y)
    xs, ys, got = [x[keep]], [y[keep]], int(keep.sum())
    while got < n:
        more = int((n - got) * s * s / part.area_xy_mm2 * 1.1) + 16
        x, y = rng.uniform(0, s, more), rng.uniform(0, s, more)
        keep = part.contains(x, y)
        xs.append(x[keep])
        ys.append(y[keep])
        got += int(keep.sum())
    return np.concatenate(xs)[:n], np.concatenate(ys)[:n]


def sample_points(
    wp: Workpiece,
    *,
    pattern: str | None = None,
    outline: str = "square",
    pitch_mm: float | None = None,
    along_mm: float | None = None,
    noise_mm: float = 0.0035,
    jitter_mm: float | None = None,
    seed: int = 0,
    scattered: bool = False,
    n_points: int | None = None,
    origin_mm: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """A measured cloud of the workpiece: a measuring pattern clipped to a part outline.

    Parameters
    ----------
    pattern : str, optional
        ``grid`` (default): a square grid of ``pitch_mm`` including the square's edges.
        ``rings``: concentric circles about the centre, as a CMM measures a round part, ``pitch_mm``
        apart (default 0.5 mm) with samples ``along_mm`` apart on each (default the ring spacing);
        the outermost ring of the disc lies half a spacing inside its edge.
        ``lines``: a laser line scanner, lines along x ``pitch_mm`` apart (default 0.5 mm), samples
        ``along_mm`` apart on each (default a tenth of the line spacing), with jitter.
        ``scattered``: uniform random points on the part.
        Defaults scale with the part like the grid (``min(1, size / 100)``).
    outline : str
        The part's outline (:func:`workpiece_outline`): ``square`` (default), ``disc``, ``L``,
        ``holes``; points off the part are dropped (points on its edge kept).
    pitch_mm : float, optional
        Grid pitch, ring spacing or line spacing (see above).
    along_mm : float, optional
        Spacing along a ring or a line.
    noise_mm : float
        Standard deviation of Gaussian z noise (the paper's probe: 3.5 µm).
    jitter_mm : float, optional
        Standard deviation of each line's offset across (lines; each sample also moves by a tenth
        of it in x and y), or of every sample's xy position (rings, scattered). Default: a tenth of
        the line spacing for lines, 0 otherwise.
    scattered : bool
        The same as ``pattern="scattered"`` (kept from before patterns existed).
    n_points : int, optional
        Points of a scattered cloud (default: as many as the grid would put on the part).
    origin_mm : (3,) float
        Offset added to the points (CMM clouds sit at machine offsets).

    Returns
    -------
    (n, 3) float
        In the pattern's order (grid: x-major; rings: ring by ring outwards; lines: line by line).
        The defaults (grid, square) give the same points, bit for bit, as before patterns existed.
    """
    if scattered and pattern not in (None, "scattered"):
        raise InputError(f"--scattered and --pattern {pattern} contradict each other: give one of them")
    pattern = "scattered" if scattered else (pattern or "grid")
    if pattern not in PATTERNS:
        raise InputError(f"unknown pattern {pattern!r}: choose one of {', '.join(PATTERNS)}")
    part = workpiece_outline(wp, outline)
    rng = np.random.default_rng(seed)
    s = wp.size_mm
    pitch_mm, along_mm = _pattern_spacing(pattern, s, pitch_mm, along_mm)
    if jitter_mm is None:
        jitter_mm = pitch_mm / 10.0 if pattern == "lines" else 0.0
    if not (np.isfinite(jitter_mm) and 0 <= jitter_mm <= pitch_mm):
        raise InputError(f"--jitter-mm {jitter_mm} is out of range: give 0 to the pitch")
    m = int(round(s / pitch_mm)) + 1
    if pattern == "grid":
        _check_count(m * m, f"--pitch-mm {pitch_mm}")
        g = np.linspace(0.0, s, m)
        X, Y = np.meshgrid(g, g, indexing="ij")
        x, y = X.ravel(), Y.ravel()
    elif pattern == "scattered":
        n = n_points or (m * m if part.name == "square" else int(round(m * m * part.area_xy_mm2 / (s * s))))
        _check_count(n, "the scattered pattern")
        x, y = _scattered_xy(part, n, rng)
    elif pattern == "rings":
        x, y = _rings_xy(s, pitch_mm, along_mm)
    else:
        x, y = _lines_xy(s, pitch_mm, along_mm, jitter_mm, rng)
    if jitter_mm > 0 and pattern in ("rings", "scattered"):
        x, y = x + rng.normal(0.0, jitter_mm, x.size), y + rng.normal(0.0, jitter_mm, y.size)
    if part.name != "square" or pattern in ("rings", "lines") or jitter_mm > 0:
        keep = part.contains(x, y)
        x, y = x[keep], y[keep]
    z = wp.height(x, y) + rng.normal(0.0, noise_mm, x.size) if noise_mm > 0 else wp.height(x, y)
    return np.column_stack([x, y, z]) + np.asarray(origin_mm, float)
