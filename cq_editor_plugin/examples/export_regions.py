"""Segment a workpiece, export the regions (STEP files, manifest, report) and show them read back.

Open this file in CQ-editor and render it (F5). The OUTDIR (``OUTDIR`` below; the same folder
``freeseg segment CLOUD -o OUTDIR`` writes) is replaced at every render. Each region is read back
from its own ``regions/Rxx.step`` and shown in its kind's colour, so what you see is what a CAM
system will import; ``report.html`` in OUTDIR has the plots and tables. The faces are shown
through ``fsq.display_object``: meshed once at a deflection fitting the part, not at CQ-editor's
far finer viewer deviation.
"""

import json
import tempfile
from pathlib import Path

import cadquery as cq  # CQ-editor also injects it as `cq`

import cq_editor_plugin as fsq  # import first: Workplane method, and libraries kept across renders
import freeseg_cad as fs

NAME = "paper"
SIZE_MM = 40.0
PITCH_MM = 1.0
OUTDIR = Path(tempfile.gettempdir()) / "freeseg_cq_editor_export"
REPORT = True  # also write report.html and plots/ (a few seconds)

if "show_object" not in globals():  # run outside CQ-editor: print instead of showing

    def show_object(obj, name=None, options=None):
        print(f"show_object({name!r}): {type(obj).__name__} {options}")

    def log(message):
        print(message)


points = fs.sample_points(fs.workpiece(NAME, SIZE_MM), pitch_mm=PITCH_MM)
result = fs.segment(points, toolpaths=False)
out = result.export(OUTDIR, force=True, report=REPORT)
manifest = json.loads((out / "manifest.json").read_text())
log(f"wrote {len(manifest['regions'])} regions to {out}" + (f"; see {out / 'report.html'}" if REPORT else ""))

faces = [cq.importers.importStep(str(out / r["step"])).val() for r in manifest["regions"]]  # as CAM sees them
tol = fsq.display_deflection_mm(faces)  # meshed once for display at a deflection fitting the part
for region, face in zip(manifest["regions"], faces, strict=True):
    show_object(
        fsq.display_object(face, deflection_mm=tol),
        name=region["id"],
        options={"color": fsq.colour_of(region["kind"]), "alpha": 1.0, "edgecolor": "#1a1a1a"},
    )
