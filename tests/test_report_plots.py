"""The report's plots without a run: rasters at screen resolution, the kind map's colours, tick labels,
and region labels that never overlap (leader lines, numbers when regions are many)."""

from __future__ import annotations

import numpy as np
import pytest

from freeseg_cad.constants import KIND_COLOURS, KINDS
from freeseg_cad.fit import detect_grid
from freeseg_cad.manifest import Manifest, RegionRecord
from freeseg_cad.plot_labels import box_sums, place_labels, short_label
from freeseg_cad.plotdata import PlotData
from freeseg_cad.plots import raster, write_plots

PIL = pytest.importorskip("PIL.Image")


def _region(rid: str, kind: str = "convex") -> RegionRecord:
    return RegionRecord(
        id=rid,
        kind=kind,
        area_mm2=1.0,
        points=1,
        purity=1.0,
        min_radius_of_curvature_mm=None,
        centroid_uv=[],
        outline_uv=[],
    )


def _manifest(regions=()) -> Manifest:
    return Manifest(input={}, fit={}, surface_area_mm2=float("nan"), regions=tuple(regions))


def _data(u, v, kind, region, regions=(), columns=None) -> PlotData:
    grid = detect_grid(np.column_stack([u, v]))
    return PlotData(
        manifest=_manifest(regions),
        u=u,
        v=v,
        kind_code=kind,
        region_code=region,
        columns=columns or {},
        grid=grid,
        colours=dict(KIND_COLOURS),
    )


def _fine_grid_data(nx=1000, ny=700, pitch=0.1):
    """A 7e5-point grid finer than the screen, kinds by an analytic rule: convex for u < 30 mm,
    concave in the disc of radius 15 mm about (60, 35), saddle elsewhere."""
    gu, gv = np.meshgrid(np.arange(nx) * pitch, np.arange(ny) * pitch)
    u, v = gu.ravel(), gv.ravel()
    kind = np.full(u.shape, KINDS.index("saddle"))
    kind[u < 30.0] = KINDS.index("convex")
    kind[(u - 60.0) ** 2 + (v - 35.0) ** 2 < 15.0**2] = KINDS.index("concave")
    z = 1e-3 * np.sin(u) * np.cos(v)
    d = _data(u, v, kind, np.full(u.shape, -1), columns={"K": z, "H": -z, "z": z, "z_fit": 0.9 * z})
    return d, kind


def test_rasters_are_the_nearest_points_at_screen_resolution():
    """A grid finer than the axes is shown node-nearest-to-pixel-centre, one pixel per screen pixel."""
    d, _ = _fine_grid_data()
    r = raster(d, 457, 320)
    assert r.index.shape == (320, 457) and not r.exact and (r.index >= 0).all()
    u0, u1, v0, v1 = r.extent
    assert (u0, u1, v0, v1) == pytest.approx((-0.05, 99.95, -0.05, 69.95))
    cu = u0 + (np.arange(457) + 0.5) * (u1 - u0) / 457
    cv = v0 + (np.arange(320) + 0.5) * (v1 - v0) / 320
    assert np.abs(d.u[r.index] - cu[None, :]).max() <= 0.05 + 1e-9  # half the pitch: the nearest node
    assert np.abs(d.v[r.index] - cv[:, None]).max() <= 0.05 + 1e-9
    small = raster(d, 5000, 5000)  # a grid coarser than the screen: one pixel per node, exactly
    assert small.exact and small.index.shape == (700, 1000)
    assert np.array_equal(np.sort(small.index.ravel()), np.arange(d.n))


def test_scattered_raster_shows_the_nearest_point():
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(3)
    uv = rng.uniform(0, 50, size=(3000, 2))
    d = PlotData(
        manifest=_manifest(),
        u=uv[:, 0],
        v=uv[:, 1],
        kind_code=np.zeros(3000, int),
        region_code=np.full(3000, -1),
        columns={},
        grid=None,
        colours={},
    )
    r = raster(d, 300, 300)
    assert max(r.index.shape) <= 300 and (r.index >= 0).mean() > 0.99
    u0, u1, v0, v1 = r.extent
    nv, nu = r.index.shape
    cu, cv = np.meshgrid(
        u0 + (np.arange(nu) + 0.5) * (u1 - u0) / nu, v0 + (np.arange(nv) + 0.5) * (v1 - v0) / nv
    )
    want = cKDTree(uv).query(np.column_stack([cu.ravel(), cv.ravel()]))[1].reshape(nv, nu)
    shown = r.index >= 0
    assert np.array_equal(r.index[shown], want[shown])


def test_kind_map_png_shows_the_kinds(tmp_path):
    """The kind map of a grid finer than the screen: bounded PNGs, kind colours in the points' shares."""
    d, kind = _fine_grid_data()
    made = write_plots(d, tmp_path)
    assert made == ["kind_map.png", "regions.png", "clusters.png", "K_map.png", "H_map.png", "deviation.png"]
    with PIL.open(tmp_path / "kind_map.png") as im:
        assert im.size[0] <= 800 and im.size[1] <= 600  # the map is drawn at the figure's pixels
        a = np.asarray(im.convert("RGB")).astype(int)
    counts, cols = {}, {}
    for name in KINDS:
        rgb = np.round(255 * np.asarray(KIND_COLOURS[name])).astype(int)
        hit = np.all(a == rgb, axis=2)
        counts[name] = int(hit.sum())
        cols[name] = float(np.nonzero(hit)[1].mean())
    total = sum(counts.values())
    assert total > 0.8 * 545 * 381  # the map's box at 110 dpi, minus the frame: ~all map pixels
    for code, name in enumerate(KINDS):
        assert counts[name] / total == pytest.approx(np.mean(kind == code), abs=0.01), name
    assert cols["convex"] < min(cols["saddle"], cols["concave"])  # convex on the left (u < 30 mm)


def test_power_tick_labels():
    from freeseg_cad.plots import _power_label

    got = [_power_label(x) for x in (0.0, 1e-3, -100.0, 10.0, 2.5e-3)]
    assert got == ["0", "10⁻³", "−10²", "10¹", "0.0025"]


def test_box_sums_match_a_loop():
    rng = np.random.default_rng(0)
    m = rng.random((17, 23)) < 0.4
    got = box_sums(m, 2, 3)
    for r in range(17):
        for c in range(23):
            assert got[r, c] == m[max(r - 2, 0) : r + 3, max(c - 3, 0) : c + 4].sum()


def test_ring_label_goes_inside_the_ring():
    """A ring's centroid is in its hole: its label goes inside the ring, not over the region it surrounds."""
    gu, gv = np.meshgrid(np.arange(201) * 0.5, np.arange(201) * 0.5)
    u, v = gu.ravel(), gv.ravel()

    def region(pu, pv):
        rr = np.hypot(np.asarray(pu) - 50.0, np.asarray(pv) - 50.0)
        return np.where(rr < 10.0, 0, np.where(rr < 20.0, 1, 2))

    d = _data(u, v, np.zeros(u.shape, int), region(u, v), [_region("DISC"), _region("RING"), _region("REST")])
    r = raster(d, 457, 457)
    pref = [d.region_centroid(i) for i in range(3)]
    assert pref[1] == pytest.approx((50.0, 50.0), abs=1e-9)  # in the disc
    got = place_labels(r.image(d.region_code, fill=-1), r.extent, [(6.0, 3.0)] * 3, preferred=pref)
    assert [int(region(*p.at)) for p in got] == [0, 1, 2] and not any(p.leader for p in got)
    assert got[0].at == pytest.approx((50.0, 50.0), abs=0.3)  # a centroid well inside stays
    assert 11.0 < np.hypot(got[1].at[0] - 50.0, got[1].at[1] - 50.0) < 19.0  # inside the ring, off its edges


def _voronoi_labels(n=130, size=400, seed=5):
    """n Voronoi cells of random sites on a size x size raster (1 mm cells), a few of them tiny."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    sites = rng.uniform(0, size, (n, 2))
    sites[-6:] = sites[0] + rng.normal(0, 3.0, (6, 2))  # six slivers crowded around one site
    cu = np.arange(size) + 0.5
    g = np.column_stack([np.tile(cu, size), np.repeat(cu, size)])
    lab = cKDTree(sites).query(g)[1].reshape(size, size)
    return lab, sites


def _overlap(a, b) -> bool:
    return a[0] < b[1] and b[0] < a[1] and a[2] < b[3] and b[2] < a[3]


def test_labels_of_many_regions_never_overlap():
    lab, sites = _voronoi_labels()
    n = len(sites)
    sizes = [(18.0, 9.0)] * n  # a "R123" label on a 400 mm map: larger than the slivers
    got = place_labels(lab, (0.0, 400.0, 0.0, 400.0), sizes, preferred=[tuple(s) for s in sites])
    placed = [p for p in got if p is not None]
    assert len(placed) == n  # everyone gets a label
    for i, a in enumerate(placed):
        for b in placed[i + 1 :]:
            assert not _overlap(a.box, b.box), (a, b)
    for p in placed:
        u0, u1, v0, v1 = (int(round(x)) for x in p.box)
        assert u1 - u0 >= 18 and v1 - v0 >= 9  # the whole label's box was reserved
        assert lab[int(p.anchor[1]), int(p.anchor[0])] == p.region  # the line ends in its region
        if not p.leader:
            assert (lab[v0:v1, u0:u1] == p.region).all()  # inside: the box lies wholly in the region
        else:  # a leader only where the box fits nowhere inside the region
            win = np.lib.stride_tricks.sliding_window_view(lab == p.region, (v1 - v0, u1 - u0))
            assert not win.all(axis=(2, 3)).any(), p
    assert sum(p.leader for p in placed) >= 3  # the slivers are labelled beside them
    # what the labels did before: centred on the centroids, they overlap here
    naive = [(s[0] - 9, s[0] + 9, s[1] - 4.5, s[1] + 4.5) for s in sites]
    assert any(_overlap(naive[i], naive[j]) for i in range(n) for j in range(i + 1, n))


def test_many_regions_get_numbers_on_the_map():
    """With more regions than NUMBERED_ABOVE the region map carries the ids' numbers, and no two of
    the labels matplotlib draws overlap on the canvas."""
    from freeseg_cad.plots import NUMBERED_ABOVE, _label_regions, _Maps

    assert short_label("R007") == "7" and short_label("R12") == "12" and short_label("DISC") == "DISC"
    lab, sites = _voronoi_labels(n=NUMBERED_ABOVE + 80, size=200)
    gu, gv = np.meshgrid(np.arange(200) * 0.5 + 0.25, np.arange(200) * 0.5 + 0.25)
    regions = [_region(f"R{i + 1:03d}") for i in range(len(sites))]
    d = _data(gu.ravel(), gv.ravel(), np.zeros(lab.size, int), lab.ravel(), regions)
    mp = _Maps(d)
    texts = _label_regions(mp)
    assert len(texts) == len(regions)
    assert sorted(int(t.get_text()) for t in texts) == list(range(1, len(regions) + 1))
    mp.fig.canvas.draw()
    boxes = [t.get_window_extent() for t in texts]
    axes = mp.ax.get_window_extent()
    for i, a in enumerate(boxes):
        assert axes.x0 - 1 <= a.x0 and a.x1 <= axes.x1 + 1 and axes.y0 - 1 <= a.y0 and a.y1 <= axes.y1 + 1
        for b in boxes[i + 1 :]:
            assert not a.overlaps(b), (a, b)
