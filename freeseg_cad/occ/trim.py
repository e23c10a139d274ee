"""Trimmed sub-faces on one B-spline surface, from a partition of its parameter domain (OCP).

Each region of a :class:`freeseg_cad.boundary.Partition` becomes one face on the fitted
``Geom_BSplineSurface`` restricted to the region's (u, v) box (``Geom_BSplineSurface::Segment``:
knot insertion, exact, the same parametrisation, so a pcurve means the same on the restriction as on
the whole surface). A region file then carries only the poles under its region: the whole 303 x 303
pole net of a 1e6-point fit is 92 000 CARTESIAN_POINTs, 7 MB per file (its cost: docs/benchmarks.md).
The faces are built bottom-up so that neighbours share topology, which is what makes them tile the
parent face without sewing:

- one ``TopoDS_Vertex`` per partition vertex, at ``S(u, v)``;
- one ``TopoDS_Edge`` per partition edge: a ``Geom2d_Line`` segment in (u, v) as the pcurve on the
  first adjacent face's surface (``BRepBuilderAPI_MakeEdge(curve2d, surface, V1, V2, 0, length)``),
  its 3D curve from ``BRepLib.BuildCurves3d`` at ``TOL.edge_tol_mm`` (1e-7 mm: curves built at the
  default tolerance changed the area read back from STEP by ~2e-6). The neighbour on the other side
  takes the same edge reversed, with the same line added as its pcurve on the neighbour's surface;
- wires assembled with ``BRep_Builder`` (no copies, no re-ordering), the outer loop
  counter-clockwise in (u, v) and holes clockwise, so the region is on the left of every edge and
  each face is ``FORWARD`` with the surface's own normal (up for the graph surfaces).

Nothing is sewn or "fixed" afterwards; :func:`tiling_report` checks the result as ``freeseg check``
checks the written files (its ``regions`` and ``tiling`` checks, :mod:`freeseg_cad.check`: BRepCheck,
areas, sewing at 1e-3 mm: free edges only on the outer boundary, no edge in three faces), optionally
after a STEP round trip of every face.
OpenCascade failures are raised as :class:`freeseg_cad.errors.TrimError`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..constants import TOL
from ..errors import TrimError
from ..surface import BSplineSurface
from .surface import face_area, to_geom_surface

__all__ = ["TrimmedFaces", "TilingReport", "build_trimmed_faces", "tiling_report"]


@dataclass(frozen=True, eq=False)
class TrimmedFaces:
    """The sub-faces and their parent.

    Attributes
    ----------
    shapes : tuple of TopoDS_Face
        One per region, in the partition's region order.
    parent_shape : TopoDS_Face
        The untrimmed face over the whole domain, on the whole fitted surface.
    areas_mm2 : (r,) float
        Area of every face (``BRepGProp`` precise overload, tol 1e-9), or NaN when not asked for.
    parent_area_mm2 : float
    max_edge_deviation_mm : float
        Largest distance between an edge's 3D curve and its curve on the surface.

    ``faces`` and ``parent`` are the same as ``cadquery.Face`` objects, made on first use:
    importing cadquery costs time beyond OpenCascade itself (docs/benchmarks.md), which the command
    line never needs.
    """

    shapes: tuple
    parent_shape: object
    areas_mm2: np.ndarray
    parent_area_mm2: float
    max_edge_deviation_mm: float = 0.0

    @functools.cached_property
    def faces(self) -> tuple:
        """The region faces as ``cadquery.Face``."""
        import cadquery as cq

        return tuple(cq.Face(f) for f in self.shapes)

    @functools.cached_property
    def parent(self):
        """The parent face as ``cadquery.Face``."""
        import cadquery as cq

        return cq.Face(self.parent_shape)


def _build_curve3d(edge, geom, surface_adaptor, length: float, tol_mm: float) -> float:
    """Build the edge's 3D curve from its pcurve and return the largest distance between the two
    (``BRepLib_ValidateEdge``, the measure ``BRepCheck`` applies).

    ``BRepLib.BuildCurves3d`` at the edge tolerance itself returned curves up to 1.5x off it
    (and then ``BRepCheck`` calls the face invalid); asked for a tenth of it, the worst of ~1000
    edges on the workpieces stayed under 1e-8 mm at the same cost. Rebuilt at a hundredth when
    still over.
    """
    from OCP.Adaptor3d import Adaptor3d_CurveOnSurface
    from OCP.BRep import BRep_Tool
    from OCP.BRepLib import BRepLib, BRepLib_ValidateEdge
    from OCP.Geom2dAdaptor import Geom2dAdaptor_Curve
    from OCP.GeomAdaptor import GeomAdaptor_Curve
    from OCP.TopLoc import TopLoc_Location

    dev = np.inf
    for target in (0.1 * tol_mm, 0.01 * tol_mm):
        if not BRepLib.BuildCurves3d_s(edge, target):
            raise TrimError(f"OpenCascade could not build a 3D edge curve at {target:g} mm")
        c3 = GeomAdaptor_Curve(BRep_Tool.Curve_s(edge, 0.0, 1.0), 0.0, length)
        pc = BRep_Tool.CurveOnSurface_s(edge, geom, TopLoc_Location(), 0.0, 1.0)
        check = BRepLib_ValidateEdge(
            c3, Adaptor3d_CurveOnSurface(Geom2dAdaptor_Curve(pc, 0.0, length), surface_adaptor), True
        )
        check.Process()
        dev = float(check.GetMaxDistance()) if check.IsDone() else np.inf
        if dev <= tol_mm:
            break
    return dev


def _face_fault(face) -> str:
    """The first fault the analyzer's wire and face checks find on ``face`` ('' if none)."""
    from OCP.BRepCheck import BRepCheck_Face, BRepCheck_NoError, BRepCheck_Wire
    from OCP.TopAbs import TopAbs_WIRE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS, TopoDS_Edge

    ex = TopExp_Explorer(face, TopAbs_WIRE)
    while ex.More():
        bw = BRepCheck_Wire(TopoDS.Wire_s(ex.Current()))
        for st in (bw.Closed(), bw.Orientation(face), bw.SelfIntersect(face, TopoDS_Edge(), TopoDS_Edge())):
            if st != BRepCheck_NoError:
                return st.name
        ex.Next()
    bf = BRepCheck_Face(face)
    for st in (bf.IntersectWires(), bf.ClassifyWires(), bf.OrientationOfWires()):
        if st != BRepCheck_NoError:
            return st.name
    return ""


def _restricted(geom, V: np.ndarray, E: np.ndarray, region_loops, domain):
    """``geom`` restricted to the (u, v) box of the region's loops (a copy, exact: knots inserted
    at the box), or ``geom`` itself when that box is (nearly) the whole domain."""
    refs = np.concatenate([np.asarray(loop, np.int64).ravel() for loop in region_loops])
    if not len(refs):
        return geom
    uv = V[E[np.where(refs >= 0, refs, ~refs)].ravel()]
    u0, u1, v0, v1 = domain
    lo = np.maximum(uv.min(axis=0), (u0, v0))
    hi = np.minimum(uv.max(axis=0), (u1, v1))
    if (hi[0] - lo[0]) * (hi[1] - lo[1]) > 0.9 * (u1 - u0) * (v1 - v0):
        return geom
    sub = geom.Copy()
    sub.Segment(float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))
    return sub


def build_trimmed_faces(
    surface: BSplineSurface,
    vertices_uv: np.ndarray,
    edges: np.ndarray,
    loops: Sequence[Sequence[np.ndarray]],
    *,
    tol_mm: float = TOL.edge_tol_mm,
    progress: Callable[[str], None] | None = None,
    areas: bool = True,
    check: bool | str = True,
    restrict: bool = True,
    parent_loops: Sequence[np.ndarray] | None = None,
) -> TrimmedFaces:
    """One trimmed face per region, neighbours sharing edges.

    Parameters
    ----------
    surface : BSplineSurface
    vertices_uv : (nv, 2) float
        Partition vertices in the parameter domain, mm.
    edges : (ne, 2) int
        Start and end vertex of each partition edge (straight in uv).
    loops : sequence of sequences of (k,) int
        Per region, the outer loop first and then its holes, as signed edge references (``e``
        forwards, ``~e`` backwards); the region lies left of each loop.
    tol_mm : float
        Tolerance of vertices and of the 3D edge curves.
    progress : callable, optional
        ``progress(message)``, called once when the edges are built (the project's protocol,
        :mod:`freeseg_cad.progress`).
    areas : bool
        Compute the areas with ``BRepGProp`` (tol 1e-9; its cost grows with the edges of each face,
        docs/benchmarks.md); without, ``areas_mm2`` and ``parent_area_mm2`` are NaN.
    check : bool or "full"
        Check every face: ``True`` runs the analyzer's wire and face checks (``BRepCheck_Wire``:
        closed, oriented, not self-intersecting on the face; ``BRepCheck_Face``: wires that do
        not intersect, classify and orient as outer loop and holes) on top of the edge check every
        edge gets (``BRepLib_ValidateEdge``, the measure ``BRepCheck`` applies). ``"full"`` runs
        ``BRepCheck_Analyzer`` itself, which adds the vertex checks in each face's context: these
        visit every edge of the face per vertex, so their cost grows with the square of a face's
        edges (both costs: docs/benchmarks.md). The tests and ``freeseg check`` (its ``regions``
        check) run the full analyzer on what this builds.
    restrict : bool
        Put each face on the surface restricted to its (u, v) box (exact; see the module notes);
        without, every face is on the one whole surface.
    parent_loops : sequence of (k,) int, optional
        The parent face's boundary as loops of signed references to the same edges (the outer
        loop counter-clockwise first, then the holes clockwise; for a partition clipped to the
        part's outline, :attr:`freeseg_cad.clip.ClippedPartition.boundary_loops`): the parent is
        then the whole surface trimmed to the outline, with the very edges of the region faces.
        Default: the whole surface over its domain rectangle.

    Returns
    -------
    TrimmedFaces

    Raises
    ------
    TrimError
        OpenCascade failed to build an edge, a 3D curve or a face, or a face is not valid.
    """
    from OCP.BRep import BRep_Builder
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace, BRepBuilderAPI_MakeVertex
    from OCP.gp import gp_Pnt

    V = np.asarray(vertices_uv, float)
    E = np.asarray(edges, np.int64)
    if V.ndim != 2 or V.shape[1] != 2 or E.ndim != 2 or E.shape[1] != 2:
        raise ValueError(f"vertices must be (nv, 2) and edges (ne, 2), got {V.shape} and {E.shape}")
    try:
        geom = to_geom_surface(surface)
        u0, u1, v0, v1 = surface.domain
        mk = BRepBuilderAPI_MakeFace(geom, u0, u1, v0, v1, tol_mm)
        if not mk.IsDone():
            raise TrimError(f"OpenCascade could not make the parent face (error {mk.Error()})")
        parent = mk.Face()
        P3 = surface.evaluate(V[:, 0], V[:, 1])
        verts = [BRepBuilderAPI_MakeVertex(gp_Pnt(*map(float, p))).Vertex() for p in P3]
        region_geom = [
            _restricted(geom, V, E, region_loops, surface.domain) if restrict else geom
            for region_loops in loops
        ]
        users: list[list[int]] = [[] for _ in range(len(E))]
        for r, region_loops in enumerate(loops):
            for loop in region_loops:
                for ref in np.asarray(loop).tolist():
                    users[ref if ref >= 0 else ~ref].append(r)
        builder = BRep_Builder()
        if progress is not None:
            progress(f"trimming: {len(E)} edges, {len(loops)} faces")
        occ_edges, max_dev = _edges(V, E, verts, users, geom, region_geom, builder, tol_mm)
        if parent_loops is not None:
            parent = _parent_on_outline(
                geom, E, V, occ_edges, parent_loops, users, region_geom, tol_mm, check
            )
        faces = [
            _region_face(builder, region_geom[r], region_loops, occ_edges, tol_mm, check, r)
            for r, region_loops in enumerate(loops)
        ]
        if areas:
            face_areas = np.array([face_area(f) for f in faces])
            parent_area = face_area(parent)
        else:
            face_areas, parent_area = np.full(len(faces), np.nan), float("nan")
    except TrimError:
        raise
    except Exception as exc:  # OCP raises Standard_Failure subclasses and RuntimeError
        raise TrimError(f"OpenCascade failed while trimming the surface: {exc}") from exc
    return TrimmedFaces(tuple(faces), parent, face_areas, float(parent_area), float(max_dev))


def _edges(V, E, verts, users, geom, region_geom, builder, tol_mm) -> tuple[list, float]:
    """One OpenCascade edge per partition edge: its pcurve (a line in uv) on every face that uses
    it, its 3D curve built on the first (:func:`_build_curve3d`); (edges, largest deviation mm)."""
    from OCP.BRep import BRep_Tool
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeEdge
    from OCP.Geom2d import Geom2d_Line
    from OCP.GeomAdaptor import GeomAdaptor_Surface
    from OCP.gp import gp_Dir2d, gp_Pnt2d
    from OCP.TopLoc import TopLoc_Location

    occ_edges = []
    max_dev = 0.0
    adaptors: dict[int, object] = {}
    for k, (a, b) in enumerate(E):
        pa, pb = V[a], V[b]
        d = pb - pa
        length = float(np.hypot(d[0], d[1]))
        if not length > 0:
            raise TrimError(f"edge {k} has zero length in the parameter domain")
        on = sorted(set(users[k])) or [None]
        surfs = [geom if r is None else region_geom[r] for r in on]
        line = Geom2d_Line(gp_Pnt2d(float(pa[0]), float(pa[1])), gp_Dir2d(float(d[0]), float(d[1])))
        me = BRepBuilderAPI_MakeEdge(line, surfs[0], verts[a], verts[b], 0.0, length)
        if not me.IsDone():
            raise TrimError(f"OpenCascade could not make edge {k} (error {me.Error()})")
        edge = me.Edge()
        key = -1 if on[0] is None else on[0]
        if key not in adaptors:
            adaptors[key] = GeomAdaptor_Surface(surfs[0])
        dev = _build_curve3d(edge, surfs[0], adaptors[key], length, tol_mm)
        if dev > tol_mm:  # pragma: no cover - not seen with the 10x margin; kept valid anyway
            builder.UpdateEdge(edge, 1.1 * dev)
            for vx in (verts[a], verts[b]):
                builder.UpdateVertex(vx, max(BRep_Tool.Tolerance_s(vx), 1.1 * dev))
        for other in surfs[1:]:
            if other is not surfs[0]:
                builder.UpdateEdge(edge, line, other, TopLoc_Location(), BRep_Tool.Tolerance_s(edge))
        max_dev = max(max_dev, dev)
        occ_edges.append(edge)
    return occ_edges, max_dev


def _region_face(builder, surface, region_loops, occ_edges, tol_mm, check, r: int):
    """Region ``r``'s face on ``surface`` from its loops of signed edge references, checked."""
    from OCP.BRepCheck import BRepCheck_Analyzer
    from OCP.TopoDS import TopoDS_Face, TopoDS_Wire

    face = TopoDS_Face()
    builder.MakeFace(face, surface, tol_mm)
    for loop in region_loops:
        wire = TopoDS_Wire()
        builder.MakeWire(wire)
        for ref in np.asarray(loop).tolist():
            builder.Add(wire, occ_edges[ref] if ref >= 0 else occ_edges[~ref].Reversed())
        wire.Closed(True)
        builder.Add(face, wire)
    if check == "full":
        if not BRepCheck_Analyzer(face).IsValid():
            raise TrimError(f"the trimmed face of region {r} is not valid (BRepCheck)")
    elif check:
        fault = _face_fault(face)
        if fault:
            raise TrimError(f"the trimmed face of region {r} is not valid (BRepCheck: {fault})")
    return face


def _parent_on_outline(geom, E, V, occ_edges, parent_loops, users, region_geom, tol_mm, check):
    """The whole surface trimmed to the loops ``parent_loops`` of the region faces' own edges
    (each given its line as a pcurve on the whole surface where it has none there yet)."""
    from OCP.BRep import BRep_Builder, BRep_Tool
    from OCP.BRepCheck import BRepCheck_Analyzer
    from OCP.Geom2d import Geom2d_Line
    from OCP.gp import gp_Dir2d, gp_Pnt2d
    from OCP.TopLoc import TopLoc_Location
    from OCP.TopoDS import TopoDS_Face, TopoDS_Wire

    builder = BRep_Builder()
    face = TopoDS_Face()
    builder.MakeFace(face, geom, tol_mm)
    for loop in parent_loops:
        wire = TopoDS_Wire()
        builder.MakeWire(wire)
        for ref in np.asarray(loop).tolist():
            k = ref if ref >= 0 else ~ref
            if all(region_geom[r] is not geom for r in users[k]):
                a, b = V[E[k, 0]], V[E[k, 1]]
                d = b - a
                line = Geom2d_Line(gp_Pnt2d(float(a[0]), float(a[1])), gp_Dir2d(float(d[0]), float(d[1])))
                tol = BRep_Tool.Tolerance_s(occ_edges[k])
                builder.UpdateEdge(occ_edges[k], line, geom, TopLoc_Location(), tol)
            builder.Add(wire, occ_edges[k] if ref >= 0 else occ_edges[k].Reversed())
        wire.Closed(True)
        builder.Add(face, wire)
    if check and not (BRepCheck_Analyzer(face).IsValid() if check == "full" else not _face_fault(face)):
        raise TrimError("the parent face trimmed to the outline is not valid (BRepCheck)")
    return face


@dataclass(frozen=True)
class TilingReport:
    """How well faces tile their parent (the kind of checks ``freeseg check`` runs as ``tiling``).

    Attributes
    ----------
    n_faces, n_valid : int
        Faces, and faces ``BRepCheck_Analyzer`` calls valid.
    area_sum_mm2, parent_area_mm2 : float
    area_rel_error : float
        ``|sum - parent| / parent`` (NaN when the areas were not integrated).
    n_free_edges : int
        Free edges after sewing all faces (tolerance ``sew_tol_mm``).
    n_free_interior : int
        Free edges with a point farther than 1e-2 mm from the faces' outer xy bounding box: gaps.
    n_multiple_edges : int
        Edges shared by three or more faces: overlaps.
    """

    n_faces: int
    n_valid: int
    area_sum_mm2: float
    parent_area_mm2: float
    area_rel_error: float
    n_free_edges: int
    n_free_interior: int
    n_multiple_edges: int

    @property
    def ok(self) -> bool:
        """Valid faces, areas within 1e-6 (where integrated), no gap, no overlap."""
        return (
            self.n_valid == self.n_faces
            and (np.isnan(self.area_rel_error) or self.area_rel_error <= 1e-6)
            and self.n_free_interior == 0
            and self.n_multiple_edges == 0
            and self.n_free_edges > 0
        )


def _ring_distance(x: float, y: float, ring) -> float:
    """Distance in xy from (x, y) to the closed polyline ``ring`` (k, 2)."""
    a = np.asarray(ring, float)
    ab = np.roll(a, -1, axis=0) - a
    along = (x - a[:, 0]) * ab[:, 0] + (y - a[:, 1]) * ab[:, 1]
    t = np.clip(along / np.maximum((ab * ab).sum(1), 1e-300), 0.0, 1.0)
    return float(np.hypot(a[:, 0] + t * ab[:, 0] - x, a[:, 1] + t * ab[:, 1] - y).min())


def _step_round_trip(face, path):
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.STEPControl import STEPControl_AsIs, STEPControl_Reader, STEPControl_Writer
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    w = STEPControl_Writer()
    w.Transfer(getattr(face, "wrapped", face), STEPControl_AsIs)
    if w.Write(str(path)) != IFSelect_RetDone:
        raise TrimError(f"could not write {path}")
    r = STEPControl_Reader()
    if r.ReadFile(str(path)) != IFSelect_RetDone:
        raise TrimError(f"could not read back {path}")
    r.TransferRoots()
    ex = TopExp_Explorer(r.OneShape(), TopAbs_FACE)
    out = []
    while ex.More():
        out.append(TopoDS.Face_s(ex.Current()))
        ex.Next()
    return out


def tiling_report(
    faces,
    parent,
    *,
    sew_tol_mm: float = 1e-3,
    through_step: bool = False,
    areas: bool = True,
    rings: Sequence[np.ndarray] | None = None,
) -> TilingReport:
    """Check that ``faces`` tile ``parent``: validity, areas, gaps and overlaps.

    Parameters
    ----------
    faces : sequence of cadquery.Face or TopoDS_Face
    parent : cadquery.Face or TopoDS_Face
    sew_tol_mm : float
        ``BRepBuilderAPI_Sewing`` tolerance (``freeseg check`` sews at 1e-3 mm too).
    through_step : bool
        Write each face to its own STEP file and read it back first (what a reader of the files sees).
    areas : bool
        Integrate the areas with ``BRepGProp`` (tol 1e-9; slow for faces with hundreds of edges,
        docs/benchmarks.md). Without, the area fields are NaN and :attr:`TilingReport.ok` does not
        judge them.
    rings : sequence of (k, 2) float, optional
        The part's outline rings (xy, mm): free edges must lie within 1e-2 mm of them (as
        ``freeseg check`` checks against the manifest's ``outline``) instead of on the faces' xy
        bounding box.

    Returns
    -------
    TilingReport
    """
    import tempfile
    from pathlib import Path

    from OCP.Bnd import Bnd_Box
    from OCP.BRep import BRep_Builder
    from OCP.BRepAdaptor import BRepAdaptor_Curve
    from OCP.BRepBndLib import BRepBndLib
    from OCP.BRepBuilderAPI import BRepBuilderAPI_Sewing
    from OCP.BRepCheck import BRepCheck_Analyzer
    from OCP.TopoDS import TopoDS, TopoDS_Compound

    raw = [getattr(f, "wrapped", f) for f in faces]
    if through_step:
        with tempfile.TemporaryDirectory() as tmp:
            raw = [g for i, f in enumerate(raw) for g in _step_round_trip(f, Path(tmp) / f"f{i}.step")]
    n_valid = sum(bool(BRepCheck_Analyzer(f).IsValid()) for f in raw)
    if areas:
        face_areas = [face_area(f) for f in raw]
        parent_area = face_area(parent)
    else:
        face_areas, parent_area = [float("nan")], float("nan")
    sew = BRepBuilderAPI_Sewing(sew_tol_mm)
    comp = TopoDS_Compound()
    bb = BRep_Builder()
    bb.MakeCompound(comp)
    for f in raw:
        sew.Add(f)
        bb.Add(comp, f)
    sew.Perform()
    box = Bnd_Box()
    BRepBndLib.AddOptimal_s(comp, box, False, False)
    x0, y0, _, x1, y1, _ = box.Get()
    interior = 0
    for i in range(1, sew.NbFreeEdges() + 1):
        c = BRepAdaptor_Curve(TopoDS.Edge_s(sew.FreeEdge(i)))
        for t in np.linspace(c.FirstParameter(), c.LastParameter(), 7):
            q = c.Value(float(t))
            if rings is not None:
                d = min(_ring_distance(q.X(), q.Y(), r) for r in rings)
            else:
                d = min(abs(q.X() - x0), abs(q.X() - x1), abs(q.Y() - y0), abs(q.Y() - y1))
            if d > 1e-2:
                interior += 1
                break
    total = float(sum(face_areas))
    return TilingReport(
        n_faces=len(raw),
        n_valid=int(n_valid),
        area_sum_mm2=total,
        parent_area_mm2=float(parent_area),
        area_rel_error=abs(total - parent_area) / parent_area,
        n_free_edges=int(sew.NbFreeEdges()),
        n_free_interior=int(interior),
        n_multiple_edges=int(sew.NbMultipleEdges()),
    )
