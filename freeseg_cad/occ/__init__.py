"""The OpenCascade adapter: every OCP call of freeseg_cad lives in this package.

The numpy/scipy stages (reading, fitting, curvature, clustering, boundaries, CAM planning) import
nothing from here; they hand plain arrays and :class:`freeseg_cad.surface.BSplineSurface` objects
to these functions, which return ``cadquery`` wrappers (``.wrapped`` holds the OCP object).
"""
