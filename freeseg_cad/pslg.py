"""Planar straight-line graphs: ring areas and the boundary loops of the faces (numpy only).

Shared by :mod:`freeseg_cad.boundary` (the Voronoi partition) and :mod:`freeseg_cad.clip` (the
partition clipped to the part's outline).
"""

from __future__ import annotations

import numpy as np

__all__ = ["ring_area", "ring_centroid", "face_loops"]


def ring_area(ring: np.ndarray) -> float:
    """Signed area of a closed polygon (k, 2) given without repeating the first vertex; > 0 CCW."""
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def ring_centroid(ring: np.ndarray) -> tuple[float, np.ndarray]:
    """Signed area and area centroid (2,) of a closed polygon."""
    x, y = ring[:, 0], ring[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cr = x * yn - xn * y
    a = 0.5 * cr.sum()
    if a == 0:
        return 0.0, ring.mean(axis=0)
    return float(a), np.array([((x + xn) * cr).sum(), ((y + yn) * cr).sum()]) / (6.0 * a)


def face_loops(V: np.ndarray, edges: np.ndarray, regs: np.ndarray, n_reg: int) -> list:
    """Every region's boundary loops in a planar straight-line graph.

    Parameters
    ----------
    V : (nv, 2) float
    edges : (ne, 2) int
    regs : (ne, 2) int
        Region left and right of every edge (-1: outside).
    n_reg : int

    Returns
    -------
    list (per region) of list of (signed area, (k,) int signed edge refs)
        The region lies left of every loop: outer loops have a positive area, holes a negative one.

    Raises
    ------
    ValueError
        An open loop (inconsistent sides).
    """
    ne = len(edges)
    he_face = np.concatenate([regs[:, 0], regs[:, 1]])
    he_tail = np.concatenate([edges[:, 0], edges[:, 1]])
    he_head = np.concatenate([edges[:, 1], edges[:, 0]])
    he_ref = np.concatenate([np.arange(ne), ~np.arange(ne)])
    inside = he_face >= 0
    he_face, he_tail, he_head, he_ref = he_face[inside], he_tail[inside], he_head[inside], he_ref[inside]
    ang = np.arctan2(*(V[he_head] - V[he_tail])[:, ::-1].T)
    # outgoing half-edges of a face at a vertex
    out: dict[tuple[int, int], list[int]] = {}
    for h, (f, t) in enumerate(zip(he_face.tolist(), he_tail.tolist(), strict=True)):
        out.setdefault((f, t), []).append(h)
    nxt = np.empty(len(he_face), np.int64)
    for h in range(len(he_face)):
        cands = out[(int(he_face[h]), int(he_head[h]))]
        if len(cands) == 1:
            nxt[h] = cands[0]
            continue
        back = np.arctan2(*(V[he_tail[h]] - V[he_head[h]])[::-1])
        # first outgoing half-edge clockwise from the way back
        turn = np.mod(back - ang[cands], 2 * np.pi)
        turn[turn <= 1e-12] = 2 * np.pi
        nxt[h] = cands[int(np.argmin(turn))]
    seen = np.zeros(len(he_face), bool)
    loops: list[list[tuple[float, np.ndarray]]] = [[] for _ in range(n_reg)]
    for h0 in range(len(he_face)):
        if seen[h0]:
            continue
        cyc = []
        h = h0
        while not seen[h]:
            seen[h] = True
            cyc.append(h)
            h = nxt[h]
        if h != h0:
            raise ValueError("inconsistent region boundary (open loop)")
        cyc = np.asarray(cyc)
        loops[int(he_face[h0])].append((ring_area(V[he_tail[cyc]]), he_ref[cyc]))
    return loops
