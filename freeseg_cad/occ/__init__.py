"""The OpenCascade adapter: every OCP and cadquery call of freeseg_cad lives in this package.

The numpy/scipy stages (reading, fitting, curvature, clustering, boundaries, CAM planning) import
nothing from here; they hand plain arrays and :class:`freeseg_cad.surface.BSplineSurface` objects
to these functions, which return OCP shapes (``TopoDS_Face``) with ``cadquery`` wrappers made on
demand (:func:`cq_face`): cadquery itself is imported only where a ``cadquery`` object is asked for.

OpenCascade's default messenger prints the transfer statistics of every STEP read and write on
stdout. The project's own calls run inside :func:`quiet_kernel`, which lowers the messenger's
printers to failures only and restores them afterwards: importing this package changes nothing in
the host process (a host that wants the kernel quiet everywhere calls ``quiet_kernel().__enter__()``
or sets the printers' trace level itself).
"""

from __future__ import annotations

import contextlib

__all__ = ["quiet_kernel", "cq_face"]


@contextlib.contextmanager
def quiet_kernel():
    """Inside the block, OpenCascade's default messenger prints failures only."""
    from OCP.Message import Message, Message_Gravity

    printers = list(Message.DefaultMessenger_s().Printers())
    saved = [p.GetTraceLevel() for p in printers]
    for p in printers:
        p.SetTraceLevel(Message_Gravity.Message_Fail)
    try:
        yield
    finally:
        for p, level in zip(printers, saved, strict=True):
            p.SetTraceLevel(level)


def cq_face(shape):
    """A ``cadquery.Face`` wrapping a ``TopoDS_Face`` (cadquery imported on first use)."""
    import cadquery as cq

    return cq.Face(shape)
