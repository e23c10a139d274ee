"""Reading written STEP files back for the checks of ``freeseg check`` (OpenCascade's own readers).

- :func:`step_faces`: the faces of a STEP file (``STEPControl_Reader``, as a CAM system's plain
  import sees them);
- :func:`face_report`: ``BRepCheck_Analyzer`` validity and the area (``BRepGProp``, precise) of faces;
- :func:`free_edges`: the faces sewn together at a tolerance: the free edges (each sampled at a few
  points) and the number of edges shared by three or more faces: gaps and overlaps.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import InputError
from . import quiet_kernel

__all__ = ["step_faces", "face_report", "free_edges"]


def step_faces(path: str | os.PathLike) -> list:
    """The faces (``TopoDS_Face``) of a STEP file, in file order.

    Raises
    ------
    InputError
        The file is missing or OpenCascade's reader refuses it.
    """
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.STEPControl import STEPControl_Reader
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such STEP file; rewrite the OUTDIR with `freeseg segment`")
    with quiet_kernel():
        r = STEPControl_Reader()
        if r.ReadFile(str(p)) != IFSelect_RetDone:
            raise InputError(f"{p}: OpenCascade's STEP reader refuses the file")
        r.TransferRoots()
        shape = r.OneShape()
    out = []
    ex = TopExp_Explorer(shape, TopAbs_FACE)
    while ex.More():
        out.append(TopoDS.Face_s(ex.Current()))
        ex.Next()
    return out


def face_report(faces) -> tuple[np.ndarray, np.ndarray]:
    """Validity (``BRepCheck_Analyzer``) and area (mm², tol 1e-9) of each face: ``(k,) bool, (k,) float``."""
    from OCP.BRepCheck import BRepCheck_Analyzer

    from .surface import face_area

    valid = np.array([bool(BRepCheck_Analyzer(f).IsValid()) for f in faces], bool)
    areas = np.array([face_area(f) for f in faces], float)
    return valid, areas


def free_edges(faces, *, sew_tol_mm: float = 1e-3, samples: int = 7) -> tuple[list[np.ndarray], int, float]:
    """Sew ``faces`` and report what is left open.

    Parameters
    ----------
    faces : sequence of TopoDS_Face
    sew_tol_mm : float
        ``BRepBuilderAPI_Sewing`` tolerance.
    samples : int
        Points taken along each free edge.

    Returns
    -------
    free : list of (samples, 3) float
        Points along each free edge, mm.
    n_multiple : int
        Edges shared by three or more faces (overlaps).
    free_length_mm : float
    """
    from OCP.BRepAdaptor import BRepAdaptor_Curve
    from OCP.BRepBuilderAPI import BRepBuilderAPI_Sewing
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.TopoDS import TopoDS

    sew = BRepBuilderAPI_Sewing(sew_tol_mm)
    for f in faces:
        sew.Add(f)
    sew.Perform()
    out, length = [], 0.0
    for i in range(1, sew.NbFreeEdges() + 1):
        e = TopoDS.Edge_s(sew.FreeEdge(i))
        g = GProp_GProps()
        BRepGProp.LinearProperties_s(e, g)
        length += g.Mass()
        c = BRepAdaptor_Curve(e)
        pts = [c.Value(float(t)) for t in np.linspace(c.FirstParameter(), c.LastParameter(), samples)]
        out.append(np.array([[q.X(), q.Y(), q.Z()] for q in pts]))
    return out, int(sew.NbMultipleEdges()), float(length)
