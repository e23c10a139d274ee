"""The CadQuery Workplane method: regions on the stack, and the chain goes on.

Open this file in CQ-editor and render it (F5). ``cq.Workplane().freeseg_segment(cloud)`` puts
one face per region on the stack; ordinary CadQuery selectors and operations continue from there:
here the largest region is selected and thickened into a 2 mm shell, and the concave regions are
collected into their own Workplane.
"""

import cadquery as cq  # CQ-editor also injects it as `cq`

import cq_editor_plugin as fsq  # import first: registers cq.Workplane.freeseg_segment
import freeseg_cad as fs

NAME = "paper"
SIZE_MM = 40.0
THICKNESS_MM = 2.0

if "show_object" not in globals():  # run outside CQ-editor: print instead of showing

    def show_object(obj, name=None, options=None):
        print(f"show_object({name!r}): {type(obj).__name__} {options}")

    def log(message):
        print(message)


cloud = fs.sample_points(fs.workpiece(NAME, SIZE_MM), pitch_mm=1.0)
regions = cq.Workplane("XY").freeseg_segment(cloud, toolpaths=False)  # one Face per region
result = regions.freeseg_result  # the SegmentationResult behind it

largest = regions.faces(cq.selectors.AreaNthSelector(-1))  # plain CadQuery from here on
kind = result.regions[[f.isSame(largest.val()) for f in regions.vals()].index(True)].kind
shell = cq.Workplane("XY").add(largest.val().thicken(-THICKNESS_MM))
concave = cq.Workplane("XY").add([r.face for r in result.regions if r.kind == "concave"])
log(f"{regions.size()} regions; the largest is {kind}, {largest.val().Area():.0f} mm²")

show_object(regions, name="all regions", options={"color": (0.6, 0.6, 0.6), "alpha": 0.35})
show_object(shell, name=f"largest region, {THICKNESS_MM:g} mm shell", options={"color": fsq.colour_of(kind)})
if concave.size():
    show_object(concave, name="concave regions", options={"color": fsq.colour_of("concave")})
