"""The manifest's warnings about a segmentation: regions of mixed kinds, many tiny regions
(docs/format.md, "warnings")."""

from __future__ import annotations

__all__ = ["segmentation_notices", "LOW_PURITY", "SMALL_REGION_SHARE", "MANY_SMALL_REGIONS"]

#: A region whose points are less of its kind than this gets a ``low_purity`` warning.
LOW_PURITY = 0.8
#: Regions under this share of the part's area are "small" ...
SMALL_REGION_SHARE = 0.01
#: ... and more than this many of them, being most of the regions, get a ``many_small_regions`` warning.
MANY_SMALL_REGIONS = 20


def segmentation_notices(seg) -> list:
    """The manifest's warnings about a :class:`~freeseg_cad.regions.Segmentation`
    (:class:`freeseg_cad.notices.Notice`).

    - ``low_purity`` (per region): under :data:`LOW_PURITY` of the region's points are of its kind;
    - ``many_small_regions``: more than :data:`MANY_SMALL_REGIONS` regions, most of them, under
      :data:`SMALL_REGION_SHARE` of the part's area.
    """
    from .notices import Notice

    out = []
    for r in seg.regions:
        if r.points >= 10 and r.purity < LOW_PURITY:
            out.append(
                Notice(
                    "low_purity",
                    f"only {r.purity:.0%} of the region's {r.points} points are {r.kind}: its tool and "
                    f"step-over are chosen for a {r.kind} area and the rest is machined the same way; check "
                    "its finish in the simulation, or measure the part more densely there",
                    r.id,
                )
            )
    small = [r for r in seg.regions if r.area_mm2 < SMALL_REGION_SHARE * seg.parent_area_mm2]
    if len(small) > MANY_SMALL_REGIONS and len(small) > 0.5 * len(seg.regions):
        out.append(
            Notice(
                "many_small_regions",
                f"{len(small)} of the {len(seg.regions)} regions are each under "
                f"{SMALL_REGION_SHARE:.0%} of the part: the kinds change at a scale near the measuring "
                "noise or the sampling (often noisy or sparse data); each region costs a program, links "
                "and retracts: check the fit's warnings, measure the part more densely or with less "
                "noise, or fix a heavier --smoothing (one weight everywhere, no local adaptation: sharp "
                "features flatten too); with --boundary paper, use --boundary refined (the default) or "
                "fewer --clusters N",
            )
        )
    return out
