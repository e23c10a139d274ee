"""The OpenCascade adapter: every OCP call of freeseg_cad lives in this package.

The numpy/scipy stages (reading, fitting, curvature, clustering, boundaries, CAM planning) import
nothing from here; they hand plain arrays and :class:`freeseg_cad.surface.BSplineSurface` objects
to these functions, which return OCP shapes (``TopoDS_Face``) with ``cadquery`` wrappers made on
demand: cadquery itself is imported only where a ``cadquery`` object is asked for (~1.5 s beyond
OpenCascade's own import, which the command line does without).

Importing this package quietens OpenCascade's default messenger to failures only, as cadquery
does on import: otherwise every STEP write prints its transfer statistics on stdout.
"""


def _quiet_kernel() -> None:
    from OCP.Message import Message, Message_Gravity

    for printer in Message.DefaultMessenger_s().Printers():
        printer.SetTraceLevel(Message_Gravity.Message_Fail)


_quiet_kernel()
