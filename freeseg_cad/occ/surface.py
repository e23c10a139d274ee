"""Conversion between :class:`~freeseg_cad.surface.BSplineSurface` and OpenCascade."""

from __future__ import annotations

import numpy as np

from ..surface import BSplineSurface

__all__ = ["to_geom_surface", "from_geom_surface", "to_face", "face_area"]


def _knots_mults(t: np.ndarray, tol: float = 1e-12):
    t = np.asarray(t, float)
    knots, mults = [t[0]], [1]
    for x in t[1:]:
        if abs(x - knots[-1]) <= tol * max(1.0, abs(x)):
            mults[-1] += 1
        else:
            knots.append(x)
            mults.append(1)
    return knots, mults


def to_geom_surface(surf: BSplineSurface):
    """``Geom_BSplineSurface`` with the same poles, knots and degrees (a handle OCP manages)."""
    from OCP.Geom import Geom_BSplineSurface
    from OCP.gp import gp_Pnt
    from OCP.TColgp import TColgp_Array2OfPnt
    from OCP.TColStd import TColStd_Array1OfInteger, TColStd_Array1OfReal

    nu, nv = surf.n_poles
    poles = TColgp_Array2OfPnt(1, nu, 1, nv)
    P = surf.poles
    for i in range(nu):
        for j in range(nv):
            x, y, z = P[i, j]
            poles.SetValue(i + 1, j + 1, gp_Pnt(float(x), float(y), float(z)))

    def arrays(t):
        k, m = _knots_mults(t)
        ka = TColStd_Array1OfReal(1, len(k))
        ma = TColStd_Array1OfInteger(1, len(m))
        for i, (a, b) in enumerate(zip(k, m, strict=True)):
            ka.SetValue(i + 1, float(a))
            ma.SetValue(i + 1, int(b))
        return ka, ma

    ku, mu = arrays(surf.knots_u)
    kv, mv = arrays(surf.knots_v)
    return Geom_BSplineSurface(poles, ku, kv, mu, mv, surf.degree_u, surf.degree_v)


def from_geom_surface(geom) -> BSplineSurface:
    """The container back from a non-rational ``Geom_BSplineSurface``."""
    nu, nv = geom.NbUPoles(), geom.NbVPoles()
    P = np.empty((nu, nv, 3))
    for i in range(nu):
        for j in range(nv):
            p = geom.Pole(i + 1, j + 1)
            P[i, j] = (p.X(), p.Y(), p.Z())

    def flat(n_knots, knot, mult):
        out = []
        for i in range(1, n_knots + 1):
            out += [knot(i)] * mult(i)
        return np.array(out)

    ku = flat(geom.NbUKnots(), geom.UKnot, geom.UMultiplicity)
    kv = flat(geom.NbVKnots(), geom.VKnot, geom.VMultiplicity)
    return BSplineSurface(ku, kv, geom.UDegree(), geom.VDegree(), P)


def to_face(surf: BSplineSurface, *, tol: float = 1e-7):
    """The untrimmed face over the whole parameter domain, as a ``cadquery.Face``."""
    import cadquery as cq
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace

    geom = to_geom_surface(surf)
    u0, u1, v0, v1 = surf.domain
    mk = BRepBuilderAPI_MakeFace(geom, u0, u1, v0, v1, tol)
    if not mk.IsDone():
        from ..errors import TrimError

        raise TrimError(f"OpenCascade could not make a face of the fitted surface (error {mk.Error()})")
    return cq.Face(mk.Face())


def face_area(shape, *, tol: float = 1e-9) -> float:
    """Area (mm²) of a face or shape by the precise ``BRepGProp`` overload."""
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    g = GProp_GProps()
    BRepGProp.SurfaceProperties_s(getattr(shape, "wrapped", shape), g, tol)
    return float(g.Mass())
