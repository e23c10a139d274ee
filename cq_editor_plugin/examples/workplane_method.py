"""The CadQuery Workplane method: regions on the stack, and the chain goes on.

Open this file in CQ-editor and render it (F5). ``cq.Workplane().freeseg_segment(cloud)`` puts
one face per region on the stack; ordinary CadQuery selectors and operations continue from there:
here the largest region is selected, its boundary edges taken (``.edges()``: the curves a CAM
system contains a finishing operation by), and the concave regions collected into their own
Workplane.

Every object is handed to ``show_object`` through ``fsq.display_object``, which meshes it once at a
deflection fitting the part: CQ-editor would otherwise mesh the B-spline faces at its own viewer
deviation (1e-5 of the size), which takes seconds to minutes per object. (A thickened region,
``face.thicken(...)``, is a solid of offset B-spline surfaces: the slowest of all to mesh; show it
with ``fsq.display_object(solid, deflection_mm=0.1)`` if you make one.)
"""

import cadquery as cq  # CQ-editor also injects it as `cq`

import cq_editor_plugin as fsq  # import first: registers cq.Workplane.freeseg_segment
import freeseg_cad as fs

NAME = "paper"
SIZE_MM = 40.0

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
boundary = largest.edges()  # the region's outer and inner boundary edges
concave = cq.Workplane("XY").add([r.face for r in result.regions if r.kind == "concave"])
log(
    f"{regions.size()} regions; the largest is {kind}, {largest.val().Area():.0f} mm², "
    f"{boundary.size()} boundary edges, {sum(e.Length() for e in boundary.vals()):.0f} mm long"
)

tol = fsq.display_deflection_mm(regions)  # one display deflection for the whole part
show_object(
    fsq.display_object(regions, deflection_mm=tol),
    name="all regions",
    options={"color": (0.6, 0.6, 0.6), "alpha": 0.35},
)
show_object(
    fsq.display_object(largest, deflection_mm=tol),
    name="largest region",
    options={"color": fsq.colour_of(kind)},
)
show_object(
    fsq.display_object(boundary, deflection_mm=tol),
    name="largest region's boundary",
    options={"color": (0.0, 0.0, 0.0)},
)
if concave.size():
    show_object(
        fsq.display_object(concave, deflection_mm=tol),
        name="concave regions",
        options={"color": fsq.colour_of("concave")},
    )
