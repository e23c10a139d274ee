"""The z-map's swept-ball envelope against closed forms and dense stamping."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from freeseg_cad.verify.zmap import Grid, capsule_pieces, chain_pieces, envelope, min_clearance


def _full(grid: Grid, patch) -> np.ndarray:
    out = np.full(grid.shape, np.inf)
    if patch is not None:
        patch.lower(out)
    return out


def _dense(grid: Grid, tips, radii, n=2000) -> tuple[np.ndarray, float]:
    """Balls stamped at n points along each move; and the bound of their gap to the true sweep."""
    x, y = np.meshgrid(grid.xs, grid.ys)
    out = np.full(grid.shape, np.inf)
    gap = 0.0
    for a, b, r in zip(tips[:-1], tips[1:], radii, strict=True):
        step = np.linalg.norm(b - a) / (n - 1)
        gap = max(gap, step * step / (8 * r))  # two balls `step` apart: their cusp, to first order
        for t in np.linspace(0.0, 1.0, n):
            c = a + (b - a) * t + (0.0, 0.0, r)
            q = r * r - (x - c[0]) ** 2 - (y - c[1]) ** 2
            m = q >= 0
            out[m] = np.minimum(out[m], c[2] - np.sqrt(q[m]))
    return out, gap


@pytest.mark.parametrize("radius", [0.5, 1.0, 3.0])
def test_straight_pass_over_a_plane_leaves_the_exact_groove(radius):
    g = Grid.covering((0.0, 20.0, 0.0, 20.0), 0.05)
    z_tip = -0.2
    env = _full(g, envelope(g, chain_pieces(np.array([[2.0, 10.0, z_tip], [18.0, 10.0, z_tip]]), [radius])))
    x, y = np.meshgrid(g.xs, g.ys)
    d = np.abs(y - 10.0)
    inside = (x > 2.0 + radius) & (x < 18.0 - radius) & (d <= radius)
    exact = z_tip + radius - np.sqrt(radius**2 - d[inside] ** 2)
    assert inside.sum() > 1000
    assert np.abs(env[inside] - exact).max() < 1e-12
    assert np.isinf(env[d > radius + 1e-9]).all()  # nothing outside the ball's reach


@pytest.mark.parametrize("s", [0.3, 0.6, 1.2])
def test_two_passes_leave_the_cusp_of_closed_form(s):
    r, c = 2.0, 0.05
    g = Grid.covering((0.0, 10.0, 0.0, 10.0), c)
    y0 = 5.0 - s / 2
    tips = np.array([[1.0, y0, 0.0], [9.0, y0, 0.0], [9.0, y0 + s, 0.0], [1.0, y0 + s, 0.0]])
    env = _full(g, envelope(g, chain_pieces(tips, [r, r, r])))
    j = int(round(5.0 / c))  # the midline is a row of nodes
    mid = env[j, int(3 / c) : int(7 / c)]
    assert mid == pytest.approx(r - np.sqrt(r * r - (s / 2) ** 2), abs=1e-12)
    between = env[int(round(y0 / c)) + 1 : int(round((y0 + s) / c)), int(3 / c) : int(7 / c)]
    assert between.max() == pytest.approx(r - np.sqrt(r * r - (s / 2) ** 2), abs=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_inclined_moves_match_dense_stamping(seed):
    rng = np.random.default_rng(seed)
    g = Grid.covering((0.0, 12.0, 0.0, 12.0), 0.04)
    tips = np.column_stack([rng.uniform(3, 9, 4), rng.uniform(3, 9, 4), rng.uniform(-3, 3, 4)])
    radii = [1.5, 1.5, 2.0]
    env = _full(g, envelope(g, chain_pieces(tips, radii)))
    coarse, _ = _dense(g, tips, radii, n=500)
    ref, gap = _dense(g, tips, radii, n=2000)
    reached = np.isfinite(ref)
    assert (np.isfinite(env) == reached).all()
    assert (env[reached] <= ref[reached] + 1e-12).all()  # the sweep contains every stamp
    err, err_coarse = ref[reached] - env[reached], coarse[reached] - env[reached]
    # the stamps' gaps: ~step^2 / 8R under the balls (more on their steep rims), shrinking as they
    # get denser, towards the exact sweep
    assert np.median(err) <= gap
    assert np.percentile(err, 99) <= 20 * gap
    assert err.max() <= 0.5 * err_coarse.max()


_coord = st.floats(2.0, 8.0, allow_nan=False)


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.tuples(_coord, _coord, st.floats(-2.0, 2.0)), min_size=2, max_size=7),
    st.floats(0.3, 2.5),
    st.booleans(),
)
@example([(2.0, 2.0, 0.0), (2.0, 3.0, 0.0), (3.0, 2.0, 0.0)], 1.0, False)  # nodes exactly on the rim
def test_chain_equals_the_union_of_its_capsules(points, radius, vertical):
    """Cylinders plus the balls at the ends and on the bends (only where a ball can be lowest) give
    exactly the minimum over every move's own capsule: also with vertical and repeated points."""
    tips = np.array(points, float)
    if vertical:  # a plunge and a retract, and a zero-length move
        tips = np.vstack([tips[:1] + (0, 0, 3.0), tips, tips[-1:], tips[-1:] + (0, 0, 2.0)])
    g = Grid.covering((0.0, 10.0, 0.0, 10.0), 0.1)
    r = np.full(len(tips) - 1, radius)
    chain = _full(g, envelope(g, chain_pieces(tips, r)))
    union = _full(g, envelope(g, capsule_pieces(tips[:-1], tips[1:], r)))
    # off the footprint's rim (where sqrt(R^2 - d^2) turns rounding into 1e-8 and a node exactly
    # at distance R may fall either side): the same nodes covered and the same heights
    X, Y = np.meshgrid(g.xs, g.ys)
    q = np.column_stack([X.ravel(), Y.ravel()])
    a, b = tips[:-1, :2], tips[1:, :2]
    ab = b - a
    t = np.clip(((q[:, None] - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-300), 0.0, 1.0)
    dist = np.linalg.norm(q[:, None] - (a + t[..., None] * ab), axis=-1).min(axis=1).reshape(X.shape)
    off_rim = np.abs(dist - radius) > 1e-6
    assert (np.isfinite(chain) == np.isfinite(union))[off_rim].all()
    fin = np.isfinite(union) & off_rim
    assert np.abs(chain[fin] - union[fin]).max(initial=0.0) < 1e-9


def test_clearance_is_the_least_gap_under_the_whole_ball():
    """A rapid at z = 1 over a plane at 0.3 clears it by 0.7 everywhere; a dip in the middle of the
    move (not at its ends) is found too."""
    g = Grid.covering((0.0, 10.0, 0.0, 10.0), 0.05)
    floor = np.full(g.shape, 0.3)
    p0, p1 = np.array([[1.0, 5.0, 1.0]]), np.array([[9.0, 5.0, 1.0]])
    clr, node = min_clearance(g, capsule_pieces(p0, p1, [1.0]), floor, 1)
    assert clr[0] == pytest.approx(0.7, abs=1e-12)
    floor[int(5 / 0.05), int(5 / 0.05)] = 1.5  # a 1.5 mm spike under the middle of the move
    clr, node = min_clearance(g, capsule_pieces(p0, p1, [1.0]), floor, 1)
    assert clr[0] == pytest.approx(-0.5, abs=1e-12)
    assert tuple(node[0]) == (100, 100)
