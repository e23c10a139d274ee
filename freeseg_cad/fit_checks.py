"""What the samples say about themselves, independently of the fit, and the fit's warnings.

* :func:`estimate_noise`: the measurement noise from local cubic fits to small windows of samples
  (the median of their residual standard deviations): it does not depend on the global smoothing,
  so a fit that does not follow the samples shows against it.
* :func:`height_step`: the step of quantised heights (a cloud written with few decimals, a terrain
  model on a height lattice), 0 when the heights are not quantised.
* :func:`fit_notices`: the manifest's ``warnings`` about the fit (:class:`freeseg_cad.notices.Notice`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .notices import Notice

if TYPE_CHECKING:
    from .fit import FitResult
    from .fit_spline import KnotGrid

__all__ = ["estimate_noise", "height_step", "fit_notices", "NOISE_RATIO", "ALLOWANCE_SHARE"]

NOISE_WINDOW_POINTS = 40  # samples a window holds on average (a cubic has 10 coefficients)
NOISE_WINDOWS = 2000  # most windows sampled
NOISE_RATIO = 2.0  # a fit's RMS deviation this many times the noise is "well above" it
ALLOWANCE_SHARE = 0.1  # the RMS deviation may take this share of the finishing allowance
STEP_SHARE = 0.5  # quantisation noise (step / sqrt 12) over this share of the noise is a warning
FLOOR_MM = 1e-3  # deviations under a micrometre are not worth a warning (noise-free synthetic clouds)

#: The local cubic's monomials ``a^p c^q`` as (p, q), in the order of its coefficients.
_CUBIC = np.array([(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2), (3, 0), (2, 1), (1, 2), (0, 3)])
#: The monomials of degree <= 6: the products of two of the cubic's.
_SEXTIC = np.array([(p, q) for p in range(7) for q in range(7 - p)])
#: (10, 10): where in ``_SEXTIC`` the product of the cubic's i-th and j-th monomials is.
_CUBIC_PRODUCTS = np.array(
    [[[tuple(e) for e in _SEXTIC].index(tuple(a + b)) for b in _CUBIC] for a in _CUBIC], dtype=np.intp
)


def estimate_noise(xy: np.ndarray, z: np.ndarray, grid: KnotGrid, *, seed: int = 0) -> float:
    """Standard deviation (mm) of the measurement noise: the median over windows of the samples of
    the residual standard deviation of a least-squares cubic in (x, y).

    Parameters
    ----------
    xy : (n, 2) float
        Sample positions, mm.
    z : (n,) float
        Heights, mm.
    grid : KnotGrid
        The fit's knot cells: their occupancy gives the measured area, hence the sample density; a
        window is a square holding ``NOISE_WINDOW_POINTS`` samples on average, whatever the knots.

    Returns
    -------
    float
        0 when there are too few samples for a window. A cubic over a few sample spacings leaves
        the surface's own shape out to its fourth derivatives; the median keeps sharp features and
        misfires (a minority of windows) out of the figure.
    """
    n = len(z)
    occupied = np.count_nonzero(grid.counts(xy[:, 0], xy[:, 1]))
    area = max(occupied, 1) * grid.h[0] * grid.h[1]  # the measured area, mm²
    side = np.sqrt(NOISE_WINDOW_POINTS * area / max(n, 1))  # a window's side: a few sample spacings
    lo = xy.min(axis=0)
    cells = np.floor((xy - lo) / side).astype(np.int64)
    wid = cells[:, 0] * (int(cells[:, 1].max()) + 1) + cells[:, 1]
    order = np.argsort(wid, kind="stable")
    starts = np.flatnonzero(np.r_[True, np.diff(wid[order]) != 0])
    ends = np.r_[starts[1:], n]
    full = np.flatnonzero(ends - starts >= 20)
    if not full.size:
        return 0.0
    pick = np.sort(np.random.default_rng(seed).permutation(full)[:NOISE_WINDOWS])
    # the picked windows' samples, window by window, and a cubic per window from its normal equations
    lens = ends[pick] - starts[pick]
    idx = order[np.repeat(starts[pick] - np.cumsum(np.r_[0, lens[:-1]]), lens) + np.arange(lens.sum())]
    win = np.repeat(np.arange(len(pick)), lens)
    first = np.cumsum(np.r_[0, lens[:-1]])
    centre = np.add.reduceat(xy[idx], first) / lens[:, None]
    u = xy[idx] - centre[win]
    u /= np.maximum(np.maximum.reduceat(np.abs(u).max(axis=1), first), 1e-12)[win, None]
    # the cubic's monomials a^p c^q; its normal equations hold the window sums of the products of two,
    # the 28 monomials of degree <= 6 (summed once each, not the 100 entries of every window's matrix)
    pa, pc = (np.cumprod(np.c_[np.ones(len(u)), np.repeat(u[:, [k]], 6, axis=1)], axis=1) for k in (0, 1))
    A = pa[:, _CUBIC[:, 0]] * pc[:, _CUBIC[:, 1]]
    sums = np.add.reduceat(pa[:, _SEXTIC[:, 0]] * pc[:, _SEXTIC[:, 1]], first)
    AtA = sums[:, _CUBIC_PRODUCTS]
    Atz = np.add.reduceat(A * z[idx, None], first)
    coef = np.linalg.solve(AtA + 1e-12 * np.eye(10), Atz[..., None])[..., 0]
    r = z[idx] - np.einsum("nk,nk->n", A, coef[win])
    sd = np.sqrt(np.bincount(win, r * r) / (lens - 10))
    return float(np.median(sd))


def height_step(z: np.ndarray) -> float:
    """The step (mm) of heights that lie on a lattice ``z0 + k q``, or 0.

    Heights count as quantised when nearly all distinct values (99 %) lie on the lattice of the
    smallest (or else the median) difference between consecutive distinct values: a cloud written
    with four decimals has a step of 1e-4 mm; floating-point heights have none.
    """
    u = np.unique(np.asarray(z, float))
    if u.size < 3:
        return 0.0
    d = np.diff(u)
    for q in (float(d.min()), float(np.median(d))):  # the lattice's step, or a multiple where it is sparse
        if q > 1e-12 * max(np.abs(u).max(), 1.0):
            k = (u - u[0]) / q
            if np.mean(np.abs(k - np.round(k)) < 0.01) >= 0.99:
                return q
    return 0.0


def fit_notices(fit: FitResult, *, allowance_mm: float = 0.3) -> list[Notice]:
    """Warnings about the fit for the manifest's ``warnings``: the fit well above the noise, above a
    tenth of the finishing allowance, quantised heights, probe misfires left out.

    Parameters
    ----------
    fit : FitResult
        With its ``noise_mm`` and ``height_step_mm`` (:func:`freeseg_cad.fit.fit_surface` sets them).
    allowance_mm : float
        The finishing allowance (the depth of the finishing cut), mm.

    Returns
    -------
    list of Notice
        Codes ``fit_above_noise``, ``fit_above_allowance``, ``quantised_heights``,
        ``outliers_dropped``; each message says what was found, what it means and what to do.
    """
    out = []
    rms, mx, noise = fit.rms_deviation_mm, fit.max_deviation_mm, fit.noise_mm
    if rms > NOISE_RATIO * noise and rms > FLOOR_MM:
        out.append(
            Notice(
                "fit_above_noise",
                (
                    f"the fitted surface misses the samples by {rms * 1e3:.1f} µm RMS (at most "
                    f"{mx * 1e3:.0f} µm) "
                    f"while the samples scatter by only {noise * 1e3:.1f} µm about their local "
                    "shape: the surface "
                    "does not follow the part everywhere (steps, edges or overhangs a smooth height "
                    "field cannot "
                    "follow, features finer than the knot spacing, or several surfaces in one "
                    "cloud), so curvature "
                    "and kinds are unreliable there; look at the z_fit deviation in points.csv, "
                    "split the cloud "
                    "into single smooth surfaces, or measure more densely"
                ),
            )
        )
    if rms > ALLOWANCE_SHARE * allowance_mm:
        out.append(
            Notice(
                "fit_above_allowance",
                (
                    f"the fitted surface misses the samples by {rms * 1e3:.0f} µm RMS (at most "
                    f"{mx * 1e3:.0f} µm), "
                    f"more than a tenth of the {allowance_mm:g} mm finishing allowance: tool paths "
                    "on this surface "
                    "may leave material or cut into the part by that much; check the measurement (noise, "
                    "fixturing, quantised or filtered heights) before machining, or raise the allowance"
                ),
            )
        )
    step = fit.height_step_mm
    if step > 0 and step / np.sqrt(12.0) > STEP_SHARE * max(noise, 1e-12):
        levels = int(round(np.ptp(fit.z_fit) / step)) + 1 if fit.z_fit.size else 0
        out.append(
            Notice(
                "quantised_heights",
                (
                    f"the heights come in steps of {step:.3g} mm (about {levels} levels): the "
                    "rounding, not the "
                    "probe, sets the scatter, and the surface's curvature follows the terraces "
                    "rather than the "
                    "part, so the kinds and regions are unreliable; export the cloud with more decimals or "
                    "measure without the height lattice"
                ),
            )
        )
    k = int(fit.outliers.size)
    if k:
        out.append(
            Notice(
                "outliers_dropped",
                (
                    f"{k} sample{'s' if k > 1 else ''} ({k / max(len(fit.uv), 1):.2%}) stood out from their "
                    "neighbours as probe misfires and were left out of the fit (manifest "
                    "fit.outlier_indices): "
                    "check them; if they are real (a burr, a pin), the surface and its CAM ignore them"
                ),
            )
        )
    return out
