"""The project's error hierarchy: one base, a few children.

The command line turns every :class:`FreesegError` into one line on stderr that begins
``freeseg: error:`` and exit code 2. Anything else is an internal failure (exit code 1).
"""

from __future__ import annotations

__all__ = ["FreesegError", "InputError", "FitError", "TrimError", "ExportError", "CamError"]


class FreesegError(Exception):
    """Base of every error freeseg_cad raises on purpose (bad input or an impossible request)."""


class InputError(FreesegError, ValueError):
    """A cloud, tool library, machine profile or option that cannot be used.

    The message names the file, the line where there is one, what is wrong and what to do.
    """


class FitError(FreesegError):
    """The cloud cannot be fitted with a trustworthy surface (too few points, a degenerate extent,
    a fit that oscillates between the samples)."""


class TrimError(FreesegError):
    """The region boundaries could not be turned into valid trimmed faces."""


class ExportError(FreesegError):
    """The output folder cannot be written (exists and is not empty, not writable, ...)."""


class CamError(FreesegError):
    """No tool in the library can machine a region without gouging, or a CAM setting is impossible."""
