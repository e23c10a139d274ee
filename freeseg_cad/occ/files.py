"""STEP texts of a partition's faces: the writer's jobs that need OpenCascade.

:func:`step_texts` builds the trimmed faces of a partition and translates them to Part 21 text,
one region file per region and the assembly. It is a module-level function of picklable arguments
(a :class:`~freeseg_cad.surface.BSplineSurface` and a :class:`~freeseg_cad.boundary.Partition` are
arrays), so the executor can run it in a worker process beside the CAM planning; the texts carry no
user-defined attributes yet (they depend on the CAM plan): :func:`freeseg_cad.occ.step.add_attributes`
appends them, a text operation.
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from pathlib import Path

from ..surface import BSplineSurface

__all__ = ["step_texts"]


def step_texts(
    surface: BSplineSurface,
    partition,
    names: Sequence[str],
    colours: Sequence[tuple[float, float, float]],
    *,
    regions: bool = True,
    assembly: bool = True,
    solid_colour: tuple[float, float, float] | None = None,
    rings=None,
    faces=None,
    offset_mm=(0.0, 0.0, 0.0),
) -> dict[str, str]:
    """The region files and the assembly of a partition, as STEP text.

    Parameters
    ----------
    surface : BSplineSurface
    partition : freeseg_cad.boundary.Partition
        The regions' loops in uv (one face each, in this order).
    names, colours : sequences of str and (3,) float
        Per region: its id (``"R01"``) and sRGB colour in 0..1.
    regions, assembly : bool
        Which texts to make: ``regions/<id>.step`` per region; ``assembly.step`` and
        ``boundaries.step`` (each region's boundary wires, for containment).
    solid_colour : (3,) float, optional
        Put the workpiece block (its top split into the region faces) into the assembly, in this colour.
    rings : sequence of (k, 2) float, optional
        The block's xy outline (outer ring first, then holes): its walls stand on it; default the
        surface's domain rectangle.
    faces : freeseg_cad.occ.trim.TrimmedFaces, optional
        The faces, where they are already built in this process (else built here).
    offset_mm : (3,) float
        Program zero in cloud coordinates: every shape is written at ``cloud - offset_mm`` (the
        G-code's coordinates, ``machining.program_zero_mm``); default the cloud's own.

    Returns
    -------
    dict of str -> str
        OUTDIR-relative file name -> Part 21 text (ASCII).

    Raises
    ------
    TrimError
        The faces could not be built valid.
    ExportError
        OpenCascade could not translate or write a file.
    """
    from . import quiet_kernel
    from .warm import LOCK

    with LOCK, quiet_kernel():  # never beside a warm-up's translation (freeseg_cad.occ.warm)
        return _step_texts(
            surface,
            partition,
            names,
            colours,
            regions=regions,
            assembly=assembly,
            solid_colour=solid_colour,
            rings=rings,
            faces=faces,
            offset_mm=offset_mm,
        )


def _moved(shape, offset_mm):
    """``shape`` translated by ``-offset_mm`` (geometry copied: no location left on the shape)."""
    from OCP.BRepBuilderAPI import BRepBuilderAPI_Transform
    from OCP.gp import gp_Trsf, gp_Vec

    t = gp_Trsf()
    t.SetTranslation(gp_Vec(*(-float(a) for a in offset_mm)))
    return BRepBuilderAPI_Transform(shape, t, True).Shape()


def _step_texts(
    surface, partition, names, colours, *, regions, assembly, solid_colour, rings, faces, offset_mm
) -> dict[str, str]:
    from ..constants import SOLID_COLOUR
    from .step import write_assembly_step, write_boundaries_step, write_region_step
    from .trim import build_trimmed_faces

    if faces is None:
        faces = build_trimmed_faces(
            surface, partition.vertices, partition.edges, partition.loops, areas=False, check=True
        )
    shapes = faces.shapes
    moved = any(float(a) != 0.0 for a in offset_mm)
    if moved:
        shapes = tuple(_moved(f, offset_mm) for f in shapes)
    if not (len(shapes) == len(names) == len(colours)):
        raise ValueError(f"{len(shapes)} faces, {len(names)} names and {len(colours)} colours")
    out: dict[str, str] = {}
    with tempfile.TemporaryDirectory(prefix="freeseg-step-") as tmp:
        folder = Path(tmp)
        if regions:
            for name, face, rgb in zip(names, shapes, colours, strict=True):
                path = folder / f"{name}.step"
                write_region_step(path, face, name=name, rgb=rgb, attributes={})
                out[f"regions/{name}.step"] = path.read_text(encoding="ascii")
        if assembly:
            block = None
            if solid_colour is not None:
                from .solid import block_solid

                solid = block_solid(surface, list(faces.shapes), rings=rings)
                block = (
                    "workpiece",
                    _moved(solid, offset_mm) if moved else solid,
                    solid_colour or SOLID_COLOUR,
                )
            parts = list(zip(names, shapes, colours, strict=True))
            path = folder / "assembly.step"
            write_assembly_step(path, parts, solid=block, name="freeseg")
            out["assembly.step"] = path.read_text(encoding="ascii")
            path = folder / "boundaries.step"
            write_boundaries_step(path, [(n, f, c, {"region_id": n}) for n, f, c in parts])
            out["boundaries.step"] = path.read_text(encoding="ascii")
    return out
