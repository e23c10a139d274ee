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


def block_solid(surface: BSplineSurface, top_faces, *, depth_mm: float | None = None, tol: float = 1e-6):
    """A valid solid: ``top_faces`` (that tile the surface), four vertical sides, a flat bottom.

    Parameters
    ----------
    surface : BSplineSurface
        Graph surface over its rectangular domain.
    top_faces : sequence of cadquery.Face or TopoDS_Face
        The faces tiling the top (the untrimmed face, or the region faces).
    depth_mm : float, optional
        Bottom below the lowest point of the surface (default: 10% of the xy diagonal, >= 5 mm).

    Returns
    -------
    cadquery.Solid
    """
    import cadquery as cq
    from OCP.BRepBuilderAPI import (
        BRepBuilderAPI_MakeEdge,
        BRepBuilderAPI_MakeFace,
        BRepBuilderAPI_MakeSolid,
        BRepBuilderAPI_MakeWire,
        BRepBuilderAPI_Sewing,
    )
    from OCP.BRepCheck import BRepCheck_Analyzer
    from OCP.ShapeFix import ShapeFix_Solid
    from OCP.TopAbs import TopAbs_SHELL
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    u0, u1, v0, v1 = surface.domain
    diag = float(np.hypot(u1 - u0, v1 - v0))
    # the boundary of the top, as the surface's own iso-curves (exact: extract from the geometry)
    from .surface import to_geom_surface

    geom = to_geom_surface(surface)
    sides = [
        ("v", v0, u0, u1), ("u", u1, v0, v1), ("v", v1, u1, u0), ("u", u0, v1, v0)
    ]
    zs = surface.evaluate(
        np.r_[np.linspace(u0, u1, 101), np.full(101, u1), np.linspace(u0, u1, 101), np.full(101, u0)],
        np.r_[np.full(101, v0), np.linspace(v0, v1, 101), np.full(101, v1), np.linspace(v0, v1, 101)],
    )[:, 2]
    depth = depth_mm if depth_mm is not None else max(0.1 * diag, 5.0)
    zb = float(min(zs.min(), surface.poles[..., 2].min()) - depth)
    sew = BRepBuilderAPI_Sewing(tol)
    for f in top_faces:
        sew.Add(getattr(f, "wrapped", f))
    corners = []
    for axis, c, a, b in sides:
        iso = geom.VIso(c) if axis == "v" else geom.UIso(c)
        e_top = BRepBuilderAPI_MakeEdge(iso, min(a, b), max(a, b)).Edge()
        pa = np.array([a, c] if axis == "v" else [c, a], float)
        pb = np.array([b, c] if axis == "v" else [c, b], float)
        za = float(surface.evaluate(pa[:1], pa[1:])[0, 2])
        zb_ = float(surface.evaluate(pb[:1], pb[1:])[0, 2])
        corners.append((pa, za))
        w = BRepBuilderAPI_MakeWire()
        w.Add(e_top)
        w.Add(_line((*pb, zb_), (*pb, zb)))
        w.Add(_line((*pb, zb), (*pa, zb)))
        w.Add(_line((*pa, zb), (*pa, za)))
        if not w.IsDone():
            raise TrimError("could not close a side wall of the workpiece block")
        mf = BRepBuilderAPI_MakeFace(w.Wire(), True)
        if not mf.IsDone():
            raise TrimError("could not make a side wall of the workpiece block")
        sew.Add(mf.Face())
    wb = BRepBuilderAPI_MakeWire()
    for k in range(4):
        p, q = corners[k][0], corners[(k + 1) % 4][0]
        wb.Add(_line((*p, zb), (*q, zb)))
    sew.Add(BRepBuilderAPI_MakeFace(wb.Wire(), True).Face())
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
