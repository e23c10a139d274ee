"""Machining time of a sequence of straight moves: feed only, and with acceleration and corner speeds.

The time model of the manifest's ``toolpath.time_s`` and of :func:`freeseg_cad.cam.gcode.parse_gcode`
(one function for both, so a re-parse of a written file gives the same figure):

- every move is a straight line at its programmed rate (G1: the feed ``F``; G0: the machine's rapid
  rate), started and ended at the speeds the planner allows at its ends;
- the path accelerates and decelerates at ``max_acceleration_mm_s2`` (a trapezoidal speed profile per
  move, a triangle where the move is too short to reach its rate);
- the speed through the corner between two moves follows the junction-deviation rule of grbl-type
  planners: a circle tangent to both moves whose closest point is ``junction_deviation_mm`` from the
  corner, run at the acceleration limit, ``v^2 = a delta sin(theta/2) / (1 - sin(theta/2))`` with
  ``theta`` the angle between the reversed incoming and the outgoing direction (straight on: no
  limit; a reversal: a stop); never above either move's rate;
- a program starts and ends at rest.

``time_s_feed_only`` (every move at its rate, no acceleration) stays beside it.

The speeds at the junctions are the classic two-pass plan (forward: what can be reached by
accelerating from the start; backward: what can still be braked before the end), each pass the
recurrence ``q[i+1] = min(limit[i+1], q[i] + 2 a L[i])`` on squared speeds, which unrolls to
``q = S + cummin(limit - S)`` with ``S`` the running sum of ``2 a L``: vectorised, no loop per move.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

__all__ = ["Kinematics", "move_times", "feed_only_times", "trapezoid_time_s"]


@dataclass(frozen=True)
class Kinematics:
    """The rates of the time model.

    Attributes
    ----------
    rapid_mm_min : float
        G0 rate.
    max_acceleration_mm_s2 : float or None
        Path acceleration; None: no acceleration model (every move at its rate).
    junction_deviation_mm : float
        Corner rule (see the module notes); 0 stops at every corner that is not straight on.
    """

    rapid_mm_min: float
    max_acceleration_mm_s2: float | None = None
    junction_deviation_mm: float = 0.0

    @classmethod
    def of(cls, machine) -> Kinematics:
        """The kinematics of a :class:`~freeseg_cad.cam.library.Machine`."""
        return cls(
            float(machine.rapid_mm_min),
            float(machine.max_acceleration_mm_s2),
            float(machine.junction_deviation_mm),
        )

    def comment(self) -> str:
        """The G-code comment body that lets :func:`parse_gcode` re-time a file on its own."""
        s = f"freeseg rapid_mm_min={self.rapid_mm_min:g}"
        if self.max_acceleration_mm_s2 is not None:
            s += (
                f" max_acceleration_mm_s2={self.max_acceleration_mm_s2:g}"
                f" junction_deviation_mm={self.junction_deviation_mm:g}"
            )
        return s

    @classmethod
    def from_comment(cls, text: str) -> Kinematics | None:
        """The kinematics of a G-code text's ``(freeseg rapid_mm_min=...)`` comment, or None."""
        m = re.search(r"\(freeseg rapid_mm_min=([0-9.eE+-]+)([^)]*)\)", text)
        if not m:
            return None
        rest = m.group(2)
        a = re.search(r"max_acceleration_mm_s2=([0-9.eE+-]+)", rest)
        j = re.search(r"junction_deviation_mm=([0-9.eE+-]+)", rest)
        return cls(
            float(m.group(1)),
            float(a.group(1)) if a else None,
            float(j.group(1)) if j else 0.0,
        )


def feed_only_times(lengths_mm: np.ndarray, rate_mm_min: np.ndarray) -> np.ndarray:
    """``length / rate`` per move, s (0 for a zero-length move)."""
    L = np.asarray(lengths_mm, float)
    v = np.asarray(rate_mm_min, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(L > 0, L / v * 60.0, 0.0)


def trapezoid_time_s(length_mm, v_mm_s, u_mm_s, w_mm_s, accel_mm_s2) -> np.ndarray:
    """Time of a straight move of length L entered at ``u``, left at ``w``, cruising at most at ``v``.

    Trapezoid where the move reaches ``v``: ``(v-u)/a + (v-w)/a + (L - (2v² - u² - w²)/(2a)) / v``;
    otherwise a triangle peaking at ``sqrt((2 a L + u² + w²) / 2)``. Arrays broadcast; ``u, w <= v``
    and ``|u² - w²| <= 2 a L`` (what the planner guarantees).

    >>> float(trapezoid_time_s(100.0, 100.0, 0.0, 0.0, 1000.0))   # 0.1 s up, 0.9 s cruise, 0.1 s down
    1.1
    """
    L, v, u, w, a = np.broadcast_arrays(
        *(np.asarray(x, float) for x in (length_mm, v_mm_s, u_mm_s, w_mm_s, accel_mm_s2))
    )
    peak2 = (2.0 * a * L + u * u + w * w) / 2.0
    with np.errstate(invalid="ignore", divide="ignore"):
        cruise = L - (2.0 * v * v - u * u - w * w) / (2.0 * a)
        trap = (2.0 * v - u - w) / a + cruise / v
        tri = (2.0 * np.sqrt(np.maximum(peak2, 0.0)) - u - w) / a
    return np.where(L > 0, np.where(peak2 >= v * v, trap, tri), 0.0)


def _junction_limits(d: np.ndarray, v: np.ndarray, accel: float, jd: float) -> np.ndarray:
    """Squared speed limits at the n + 1 ends of n moves with unit directions ``d`` (n, 3)."""
    n = len(d)
    lim = np.zeros(n + 1)
    if n > 1:
        cos_theta = -np.einsum("ij,ij->i", d[:-1], d[1:])
        sin_half = np.sqrt(np.clip(0.5 * (1.0 - cos_theta), 0.0, 1.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            vj2 = np.where(sin_half >= 1.0 - 1e-12, np.inf, accel * jd * sin_half / (1.0 - sin_half))
        lim[1:-1] = np.minimum(vj2, np.minimum(v[:-1], v[1:]) ** 2)
    return lim


def move_times(
    xyz: np.ndarray, rate_mm_min: np.ndarray, *, accel_mm_s2: float | None, junction_deviation_mm: float = 0.0
) -> np.ndarray:
    """Time of each move of a polyline under the acceleration model, s.

    Parameters
    ----------
    xyz : (n + 1, 3) float
        Positions, mm; move ``i`` runs from ``xyz[i]`` to ``xyz[i + 1]``.
    rate_mm_min : (n,) float
        Programmed rate of each move (feed or rapid), mm/min.
    accel_mm_s2 : float or None
        Path acceleration; None (or inf): :func:`feed_only_times`.
    junction_deviation_mm : float

    Returns
    -------
    (n,) float
        Seconds per move (0 for zero-length moves, which do not break a corner). The sequence starts
        and ends at rest.
    """
    xyz = np.asarray(xyz, float).reshape(-1, 3)
    rate = np.asarray(rate_mm_min, float)
    seg = np.diff(xyz, axis=0)
    L = np.linalg.norm(seg, axis=1)
    if accel_mm_s2 is None or not math.isfinite(accel_mm_s2):
        return feed_only_times(L, rate)
    out = np.zeros(len(L))
    keep = np.flatnonzero(L > 0)
    if len(keep) == 0:
        return out
    a = float(accel_mm_s2)
    Lk = L[keep]
    v = rate[keep] / 60.0
    d = seg[keep] / Lk[:, None]
    lim = _junction_limits(d, v, a, float(junction_deviation_mm))
    c = 2.0 * a * Lk
    S = np.concatenate([[0.0], np.cumsum(c)])
    fwd = S + np.minimum.accumulate(lim - S)  # what accelerating from the start allows
    # backward: braking before the end, the same scan on the reversed sequence
    Sb = np.concatenate([[0.0], np.cumsum(c[::-1])])
    bwd = (Sb + np.minimum.accumulate(fwd[::-1] - Sb))[::-1]
    q = np.maximum(bwd, 0.0)
    u, w = np.sqrt(q[:-1]), np.sqrt(q[1:])
    out[keep] = trapezoid_time_s(Lk, v, np.minimum(u, v), np.minimum(w, v), a)
    return out
