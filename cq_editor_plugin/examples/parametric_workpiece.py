"""Make a parametric workpiece, measure it, segment it and show the regions on the solid block.

Open this file in CQ-editor and render it (F5); change the parameters and render again. The
workpiece is one of freeseg_cad's exact test surfaces (``paper``, ``peaks``, ``saddle``,
``bumps``) sampled like a CMM scan; the regions are shown in their kinds' colours, with the
measured points and the workpiece block (a solid whose top is the fitted surface, see-through).
"""

import cq_editor_plugin as fsq  # import first: Workplane method, and libraries kept across renders
import freeseg_cad as fs

NAME = "bumps"  # paper, peaks, saddle or bumps
SIZE_MM = 40.0  # edge length of the square part
PITCH_MM = 1.0  # grid pitch of the simulated scan
NOISE_MM = 0.0035  # probe noise (standard deviation)
CLUSTERS = "auto"  # or a whole number of fuzzy c-means clusters per kind
SEED = 0

if "show_object" not in globals():  # run outside CQ-editor: print instead of showing

    def show_object(obj, name=None, options=None):
        print(f"show_object({name!r}): {type(obj).__name__} {options}")

    def log(message):
        print(message)


points = fs.sample_points(fs.workpiece(NAME, SIZE_MM), pitch_mm=PITCH_MM, noise_mm=NOISE_MM, seed=SEED)
result = fs.segment(points, clusters=CLUSTERS, toolpaths=False, seed=SEED)

for r in result.regions:
    log(f"{r.id}: {r.kind:7s} {r.area_mm2:8.1f} mm²  {r.points:5d} points  purity {r.purity:.0%}")

fsq.show_segmentation(result, show_object, cloud=True, workpiece=True)
