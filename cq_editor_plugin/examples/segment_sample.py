"""Segment a shipped sample cloud and show its regions in their kinds' colours.

Open this file in CQ-editor and render it (F5). It reads ``models/samples/peaks_1mm.txt`` (a
100 x 100 mm CMM-style scan of the ``peaks`` workpiece at 1 mm pitch, 3.5 µm of noise), keeps
every ``STRIDE``-th row and column of the grid for a quick look (``STRIDE = 1``: the whole cloud,
10201 points, several seconds), segments it and shows every region named by its id (R01, R02,
...) in its kind's colour -- convex blue, concave orange, saddle green -- with a sparse sample of
the points.
"""

from pathlib import Path

import numpy as np

import cq_editor_plugin as fsq  # import first: Workplane method, and libraries kept across renders
import freeseg_cad as fs

SAMPLE = "peaks_1mm.txt"  # also paper_1mm.txt, bumps_1mm.txt, saddle_1mm.txt
STRIDE = 2  # every 2nd grid row and column (2 mm pitch); 1 for the full cloud

if "show_object" not in globals():  # run outside CQ-editor (python segment_sample.py): print instead

    def show_object(obj, name=None, options=None):
        print(f"show_object({name!r}): {type(obj).__name__} {options}")

    def log(message):
        print(message)


def sample_path(name: str) -> Path:
    """The shipped sample (models/samples/ of the source tree this plugin lives in)."""
    here = Path(__file__).resolve().parent  # CQ-editor sets __file__ to the script's path
    for folder in (here.parents[1] / "models" / "samples", Path.cwd() / "models" / "samples"):
        if (folder / name).is_file():
            return folder / name
    raise FileNotFoundError(
        f"{name}: not found in models/samples/ (run from a freeseg_cad source tree, or "
        "write one with `freeseg workpiece paper -o paper_1mm.txt`)"
    )


cloud = fs.read_cloud(sample_path(SAMPLE))
pts = cloud.points
if STRIDE > 1:  # thin the grid: keep the nodes whose row and column index are multiples of STRIDE
    pitch = np.median(np.diff(np.unique(pts[:, 0])))
    ij = np.round((pts[:, :2] - pts[:, :2].min(axis=0)) / pitch).astype(int)
    pts = pts[(ij % STRIDE == 0).all(axis=1)]

result = fs.segment(pts, toolpaths=False)
log(
    f"{SAMPLE}: {len(pts)} points, {len(result.regions)} regions: "
    + ", ".join(f"{r.id} {r.kind} {r.area_mm2:.0f} mm²" for r in result.regions)
)

fsq.show_segmentation(result, show_object, cloud=True)
