"""Warnings about data or results that do not fit the method well: the manifest's ``warnings``.

Every stage that finds something a user should know (a fit well above the noise, quantised heights,
an impure region, a spot no ball reaches, ...) returns :class:`Notice` objects; the pipeline collects
them into the manifest's ``warnings`` list, the report's box at the top and one stderr line each.
Nothing here stops a run: errors are :mod:`freeseg_cad.errors`.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Notice"]


@dataclass(frozen=True)
class Notice:
    """One warning.

    Attributes
    ----------
    code : str
        Stable, machine-readable, lower case with underscores (``"fit_above_noise"``,
        ``"rest_area"``, ...); docs/format.md lists them.
    message : str
        One sentence for the user: what was found (with its figure and unit), what it means for
        them and what to do.
    region : str or None
        The region id (``"R03"``) it concerns, or None for the whole part.
    """

    code: str
    message: str
    region: str | None = None

    def __post_init__(self) -> None:
        if not self.code or not self.code.replace("_", "").isalnum() or self.code != self.code.lower():
            raise ValueError(f"notice code must be lower_case_with_underscores, got {self.code!r}")
        if not self.message:
            raise ValueError("a notice needs a message")

    def to_json(self) -> dict:
        """``{"code", "message", "region"}`` as in the manifest."""
        return {"code": self.code, "message": self.message, "region": self.region}

    def line(self) -> str:
        """The stderr line: ``freeseg: warning: [R03] message (code)``."""
        where = f"[{self.region}] " if self.region else ""
        return f"freeseg: warning: {where}{self.message} ({self.code})"
