"""freeseg_cad for CadQuery and CQ-editor.

Importing this package registers ``cadquery.Workplane.freeseg_segment`` (see
:func:`~cq_editor_plugin.plugin.freeseg_segment`) and, inside CQ-editor, keeps compiled libraries
loaded across CQ-editor's per-render module reloading (:mod:`cq_editor_plugin.keep`). Import it
first in a CQ-editor script, before anything of ``freeseg_cad`` runs::

    import cq_editor_plugin as fsq
    import freeseg_cad as fs

    res = fs.segment("part.txt", toolpaths=False)
    fsq.show_segmentation(res, show_object, cloud=True)        # regions in their kinds' colours
    faces = cq.Workplane().freeseg_segment(res).vals()        # or straight from a cloud
    show_object(fsq.display_object(faces[0]), name="R01")     # meshed to fit the part, not CQ-editor's 1e-5

Nothing in ``freeseg_cad`` itself depends on CQ-editor or Qt. docs/cq_editor.md has the details.
"""

from __future__ import annotations

import sys

from .plugin import (
    DISPLAY_ANGLE_RAD,
    DISPLAY_DEFLECTION,
    MARKER,
    METHOD_NAME,
    cloud_compound,
    colour_of,
    display_deflection_mm,
    display_object,
    freeseg_segment,
    is_ours,
    register,
    show_segmentation,
    srgb_to_linear,
    unregister,
)

__all__ = [
    "DISPLAY_ANGLE_RAD",
    "DISPLAY_DEFLECTION",
    "MARKER",
    "METHOD_NAME",
    "cloud_compound",
    "colour_of",
    "display_deflection_mm",
    "display_object",
    "freeseg_segment",
    "is_ours",
    "register",
    "show_segmentation",
    "srgb_to_linear",
    "unregister",
]

if "cq_editor.widgets.debugger" in sys.modules:  # inside CQ-editor: survive its module reloading
    from .keep import install as _install_keeper

    _install_keeper()

register()
