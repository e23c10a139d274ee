"""The workpiece solid: a block whose top is the free-form surface (or its region faces)."""

from __future__ import annotations

import numpy as np

from ..errors import TrimError
from ..surface import BSplineSurface

__all__ = ["block_solid"]


def _line(p, q):
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeEdge
    from OCP.gp import gp_Pnt

    return BRepBuilderAPI_MakeEdge(gp_Pnt(*map(float, p)), gp_Pnt(*map(float, q))).Edge()


def _top_edge(geom, a, b, tol: float):
    """The surface's curve above the straight xy segment ``a -> b`` (u = x, v = y), as an edge."""
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeEdge
    from OCP.BRepLib import BRepLib
    from OCP.Geom2d import Geom2d_Line
    from OCP.gp import gp_Dir2d, gp_Pnt2d

    d = np.asarray(b, float) - np.asarray(a, float)
    length = float(np.hypot(*d))
    line = Geom2d_Line(gp_Pnt2d(float(a[0]), float(a[1])), gp_Dir2d(float(d[0]), float(d[1])))
    edge = BRepBuilderAPI_MakeEdge(line, geom, 0.0, length).Edge()
    BRepLib.BuildCurves3d_s(edge, tol)
    return edge


def _wall(surface, geom, a, b, zb: float, tol: float):
    """The vertical planar wall under the segment ``a -> b`` of the outline, down to ``z = zb``."""
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace, BRepBuilderAPI_MakeWire

    za, zq = (float(z) for z in surface.evaluate(np.array([a[0], b[0]]), np.array([a[1], b[1]]))[:, 2])
    w = BRepBuilderAPI_MakeWire()
    w.Add(_top_edge(geom, a, b, tol))
    w.Add(_line((*b, zq), (*b, zb)))
    w.Add(_line((*b, zb), (*a, zb)))
    w.Add(_line((*a, zb), (*a, za)))
    if not w.IsDone():
        raise TrimError("could not close a side wall of the workpiece block")
    mf = BRepBuilderAPI_MakeFace(w.Wire(), True)
    if not mf.IsDone():
        raise TrimError("could not make a side wall of the workpiece block")
    return mf.Face()


def _bottom(rings, zb: float):
    """The flat bottom at ``z = zb``: the outer ring with the holes."""
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace, BRepBuilderAPI_MakeWire
    from OCP.ShapeFix import ShapeFix_Face

    wires = []
    for ring in rings:
        wb = BRepBuilderAPI_MakeWire()
        for k in range(len(ring)):
            p, q = ring[k], ring[(k + 1) % len(ring)]
            wb.Add(_line((*p, zb), (*q, zb)))
        wires.append(wb.Wire())
    mf = BRepBuilderAPI_MakeFace(wires[0], True)
    for w in wires[1:]:
        mf.Add(w)
    fix = ShapeFix_Face(mf.Face())
    fix.FixOrientation()
    fix.Perform()
    return fix.Face()


def block_solid(
    surface: BSplineSurface, top_faces, *, depth_mm: float | None = None, tol: float = 1e-6, rings=None
):
    """A valid solid: ``top_faces`` (that tile the surface), vertical walls, a flat bottom.

    Parameters
    ----------
    surface : BSplineSurface
        Graph surface (u = x, v = y, mm).
    top_faces : sequence of cadquery.Face or TopoDS_Face
        The faces tiling the top (the untrimmed face, or the region faces).
    depth_mm : float, optional
        Bottom below the lowest point of the surface (default: 10% of the xy diagonal, >= 5 mm).
    rings : sequence of (k, 2) float, optional
        The top's xy boundary: the outer ring (counter-clockwise) first, then the holes (the part's
        outline, :class:`freeseg_cad.outline.Outline`); default the domain rectangle. The walls stand
        on its straight segments.

    Returns
    -------
    cadquery.Solid

    Raises
    ------
    TrimError
        The walls, the bottom or the solid could not be made valid.
    """
    import cadquery as cq
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeSolid, BRepBuilderAPI_Sewing
    from OCP.BRepCheck import BRepCheck_Analyzer
    from OCP.ShapeFix import ShapeFix_Solid
    from OCP.TopAbs import TopAbs_SHELL
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    from .surface import to_geom_surface

    u0, u1, v0, v1 = surface.domain
    if rings is None:
        rings = [np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1]], float)]
    rings = [np.asarray(r, float) for r in rings]
    diag = float(np.hypot(u1 - u0, v1 - v0))
    geom = to_geom_surface(surface)
    dense = np.concatenate([_densified(r, diag / 200) for r in rings])
    zs = surface.evaluate(dense[:, 0], dense[:, 1])[:, 2]
    depth = depth_mm if depth_mm is not None else max(0.1 * diag, 5.0)
    zb = float(min(zs.min(), surface.poles[..., 2].min()) - depth)
    sew = BRepBuilderAPI_Sewing(tol)
    for f in top_faces:
        sew.Add(getattr(f, "wrapped", f))
    for ring in rings:
        for k in range(len(ring)):
            sew.Add(_wall(surface, geom, ring[k], ring[(k + 1) % len(ring)], zb, tol))
    sew.Add(_bottom(rings, zb))
    sew.Perform()
    ex = TopExp_Explorer(sew.SewedShape(), TopAbs_SHELL)
    if not ex.More():
        raise TrimError("sewing the workpiece block gave no shell")
    ms = BRepBuilderAPI_MakeSolid(TopoDS.Shell_s(ex.Current()))
    fix = ShapeFix_Solid(ms.Solid())
    fix.Perform()
    solid = fix.Solid()
    if not BRepCheck_Analyzer(solid).IsValid():
        raise TrimError("the workpiece block is not a valid solid")
    return cq.Solid(solid)


def _densified(ring: np.ndarray, step: float) -> np.ndarray:
    """Points along a closed ring at most ``step`` apart (its vertices included)."""
    out = []
    for k in range(len(ring)):
        p, q = ring[k], ring[(k + 1) % len(ring)]
        n = max(1, int(np.ceil(np.hypot(*(q - p)) / step)))
        out.append(p + (q - p) * (np.arange(n) / n)[:, None])
    return np.concatenate(out)
