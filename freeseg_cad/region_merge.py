"""Merging small regions into a neighbour (the refined mode's clean-up of the Voronoi components)."""

from __future__ import annotations

import numpy as np

__all__ = ["absorb_small"]


def absorb_small(
    graph,
    comp,
    comp_kind,
    point_site,
    point_kind,
    kpos,
    *,
    min_points,
    min_area,
    harmless_area,
    gentle_k,
    radius_ratio=1.25,
    max_purity=0.9,
    cell_area=None,
):
    """Merge regions that hold almost nothing into a neighbour (refined mode).

    Two kinds of candidates, smallest first, a few at a time (merges change the neighbours):

    - *tiny*: fewer than ``min_points`` points or a uv area under ``min_area``; merged into the
      neighbour with the longest shared boundary, one of the same kind first;
    - *harmless*: a uv area under ``harmless_area``, gently curved (its largest concave curvature
      at most ``gentle_k``), impure (under ``max_purity`` of its points of its kind) and next to a
      neighbour whose minimum concave radius would shrink by ``radius_ratio`` at most: merging
      then asks no (much) smaller tool of anyone. Specks of a kind flickering on measurement
      noise (where the curvatures are small: near parabolic lines and planar areas) disappear;
      small sharply curved features (a pit) and small clean patches (the lobes round a saddle)
      stay regions. Into such a neighbour of the same kind first, then the longest shared
      boundary.

    ``cell_area`` (s,) overrides the cells' areas (with an outline: the part of each cell inside it).
    Returns the new component labels (0..r-1), their kinds and the number of merges.
    """
    comp = comp.copy()
    cell_area = graph.cell_areas() if cell_area is None else cell_area
    pts_per_site = np.bincount(point_site, minlength=graph.n_sites)
    site_k = np.zeros(graph.n_sites)
    # points whose own kind is their site's: the purity of a component, as labels change
    site_kind = comp_kind[comp]
    own_per_site = np.bincount(point_site, point_kind == site_kind[point_site], minlength=graph.n_sites)
    np.maximum.at(site_k, point_site, kpos)
    ridges = graph.adjacency()
    rlen = graph.ridge_lengths()[graph.ridge_sites[:, 1] >= 0]
    kind = dict(enumerate(comp_kind.tolist()))
    merged = 0
    while True:
        labels, comp = np.unique(comp, return_inverse=True)
        ncomp = len(labels)
        kinds_now = np.array([kind[int(lab)] for lab in labels])
        if ncomp <= 1:
            return comp, kinds_now, merged
        area = np.bincount(comp, cell_area, minlength=ncomp)
        pts = np.bincount(comp, pts_per_site, minlength=ncomp)
        kmax = np.zeros(ncomp)
        np.maximum.at(kmax, comp, site_k)
        tiny = (pts < min_points) | (area < min_area)
        own = np.bincount(comp, own_per_site, minlength=ncomp)
        purity = np.where(pts > 0, own / np.maximum(pts, 1), 1.0)
        small = (area < harmless_area) & (kmax <= gentle_k) & (purity < max_purity)
        cand = np.flatnonzero(tiny | small)
        if len(cand) == 0:
            return comp, kinds_now, merged
        a, b = comp[ridges[:, 0]], comp[ridges[:, 1]]
        cross = a != b
        a, b, ln = a[cross], b[cross], rlen[cross]
        order = cand[np.lexsort((cand, area[cand]))]
        done: set[int] = set()
        changed = False
        for c in order.tolist():
            if c in done:
                continue
            sel_a, sel_b = a == c, b == c
            nb = np.concatenate([b[sel_a], a[sel_b]])
            if len(nb) == 0 or done.intersection(nb.tolist()):
                continue
            shared = np.bincount(nb, np.concatenate([ln[sel_a], ln[sel_b]]), minlength=ncomp)
            pool = np.flatnonzero(shared > 0)
            if not tiny[c]:
                pool = pool[kmax[pool] * radius_ratio >= kmax[c]]
                if len(pool) == 0:
                    continue
            same = pool[kinds_now[pool] == kinds_now[c]]
            pool = same if len(same) else pool
            target = int(pool[np.argmax(shared[pool])])
            comp[comp == c] = target
            done.update((c, target))
            merged += 1
            changed = True
        if not changed:
            return comp, kinds_now, merged
        kind = {i: int(kinds_now[i]) for i in range(ncomp)}
