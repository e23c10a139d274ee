"""Fuzzy c-means clustering per kind (paper, section 5.2) and the choice of the cluster count.

Every call into scikit-fuzzy goes through :func:`fuzzy_cmeans`, the one adapter. It turns the
project's samples-first arrays into the ``(features, samples)`` layout ``skfuzzy.cmeans`` wants,
builds the initial partition itself from ``np.random.default_rng(seed)`` (``cmeans(seed=...)``
would reseed numpy's global state), scales the stop test with the size of the problem, limits
BLAS to one thread, and reports non-convergence instead of passing it over in silence.

Features
--------
Only the position in the parameter domain, as in the paper: ``(u, v)`` scaled isotropically by
the longer side of the domain (FCM with the Euclidean distance is equivariant under a uniform
scale, so this changes conditioning only, not the clusters).

Cluster count
-------------
``clusters="auto"`` picks, per kind, the count ``c`` with the smallest Xie-Beni index

    XB(c) = sum_ik u_ik^m |x_k - v_i|^2 / (n * min_{i != j} |v_i - v_j|^2)

(Xie & Beni 1991; compactness over separation, smaller is better) over ``c_lo .. c_lo + 4``,
where ``c_lo`` is the number of spatially separate patches of the kind (connected components on a
coarse raster, :func:`raster_patches`). XB is undefined for one cluster; a kind forming a single
patch keeps ``c = 1`` unless its best XB over ``c >= 2`` is under ``XB_SPLIT`` (0.06), i.e. its
points form clearly separated groups. Measured on 4000 samples: well-separated Gaussian blobs give
XB ~0.02 at the true count; a uniform square, disc, ring or L-shaped frame gives no c with XB under
0.07.

Every patch gets a site: after clustering all kinds, a patch whose points are mostly nearer to a
site of another kind than to one of its own gets an extra site of its kind at its deepest raster
cell (the largest distance from the patch's edge), up to three rounds (:func:`cluster_kinds`).

Cost
----
Each kind is clustered on a deterministic random sub-sample of at most ``max_samples`` points; the
sweep over counts runs on at most ``sweep_samples`` of those, and the chosen count is refitted on
the whole sub-sample starting from the sweep's centres. The initial partition comes from
k-means++ seeding, which brings FCM to its stop test in tens of iterations rather than hundreds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .constants import KINDS

__all__ = [
    "FcmResult",
    "KindClusters",
    "ClusterSites",
    "XB_SPLIT",
    "fuzzy_cmeans",
    "xie_beni",
    "choose_cluster_count",
    "raster_patches",
    "cluster_kinds",
]

#: A single patch is split into c >= 2 clusters only when its best Xie-Beni index is below this.
XB_SPLIT = 0.06


@dataclass(frozen=True, eq=False)
class FcmResult:
    """One fuzzy c-means fit.

    Attributes
    ----------
    centres : (c, d) float
        Cluster centres, sorted lexicographically (first feature, then second, ...).
    memberships : (n, c) float
        Membership of each sample in each cluster; rows sum to 1.
    iterations : int
        Iterations run.
    converged : bool
        False when ``maxiter`` was reached (the RMS membership change had not fallen under
        ``tol``); ``skfuzzy.cmeans`` itself says nothing in that case.
    fpc : float
        Fuzzy partition coefficient, ``trace(U U^T) / n`` (1 = crisp, 1/c = uniform).
    objective : float
        Final value of the FCM objective ``J_m``.
    xie_beni : float
        Xie-Beni index of the fit (``nan`` for ``c = 1``).
    """

    centres: np.ndarray
    memberships: np.ndarray
    iterations: int
    converged: bool
    fpc: float
    objective: float
    xie_beni: float


def _check_samples(X) -> np.ndarray:
    X = np.asarray(X, float)
    if X.ndim != 2 or X.shape[0] < 1 or X.shape[1] < 1:
        raise ValueError(f"samples must be an (n, d) array with n, d >= 1, got shape {X.shape}")
    if not np.isfinite(X).all():
        raise ValueError("samples contain NaN or inf")
    return X


def _memberships_from_centres(X: np.ndarray, centres: np.ndarray, m: float) -> np.ndarray:
    """FCM membership update ``u_ik = 1 / sum_j (d_ik / d_jk)^(2/(m-1))``, (n, c)."""
    from scipy.spatial.distance import cdist

    d = np.fmax(cdist(X, centres), np.finfo(float).eps)
    w = d ** (-2.0 / (m - 1.0))
    return w / w.sum(axis=1, keepdims=True)


def _kmeanspp(X: np.ndarray, c: int, rng: np.random.Generator) -> np.ndarray:
    """k-means++ seeding (Arthur & Vassilvitskii 2007): c distinct samples as initial centres."""
    n = len(X)
    idx = [int(rng.integers(n))]
    d2 = ((X - X[idx[0]]) ** 2).sum(axis=1)
    for _ in range(1, c):
        total = d2.sum()
        if total <= 0:  # all remaining samples coincide with a centre
            j = int(rng.integers(n))
        else:
            j = int(rng.choice(n, p=d2 / total))
        idx.append(j)
        d2 = np.minimum(d2, ((X - X[j]) ** 2).sum(axis=1))
    return X[idx].copy()


def xie_beni(X: np.ndarray, centres: np.ndarray, memberships: np.ndarray, *, m: float = 2.0) -> float:
    """Xie-Beni validity index of a fuzzy partition (smaller is better).

    Parameters
    ----------
    X : (n, d) float
    centres : (c, d) float
    memberships : (n, c) float
    m : float
        Fuzzifier used in the fit.

    Returns
    -------
    float
        ``sum_ik u_ik^m |x_k - v_i|^2 / (n * min_{i != j} |v_i - v_j|^2)``; ``nan`` for c < 2,
        ``inf`` when two centres coincide.
    """
    from scipy.spatial.distance import cdist

    c = len(centres)
    if c < 2:
        return float("nan")
    num = float(((memberships**m) * cdist(X, centres, "sqeuclidean")).sum())
    sep = cdist(centres, centres, "sqeuclidean")
    np.fill_diagonal(sep, np.inf)
    smin = float(sep.min())
    return float("inf") if smin <= 0 else num / (len(X) * smin)


def fuzzy_cmeans(
    X,
    c: int,
    *,
    m: float = 2.0,
    tol: float = 1e-4,
    maxiter: int = 300,
    seed: int = 0,
    init_centres: np.ndarray | None = None,
) -> FcmResult:
    """Fuzzy c-means of samples ``X`` with scikit-fuzzy: the project's one adapter to ``cmeans``.

    Parameters
    ----------
    X : (n, d) float
        Samples first (converted here to the ``(d, n)`` layout of ``skfuzzy.cmeans``).
    c : int
        Number of clusters, ``1 <= c <= n``.
    m : float
        Fuzzifier (> 1; the paper's weighting exponent b).
    tol : float
        Stop when the RMS change of the memberships between two iterations is under ``tol``.
        ``cmeans`` compares the Frobenius norm over all ``c * n`` entries with its ``error``
        argument, so ``error = tol * sqrt(c * n)`` is passed: the test means the same at any n.
    maxiter : int
        Iteration limit; reaching it gives ``converged=False``.
    seed : int
        Seed of the k-means++ initialisation (``np.random.default_rng(seed)``; numpy's global
        random state is not touched).
    init_centres : (c, d) float, optional
        Start from these centres instead (their memberships form the initial partition).

    Returns
    -------
    FcmResult

    Raises
    ------
    ValueError
        Bad shapes, non-finite samples, ``c`` out of range or ``m <= 1``.

    Notes
    -----
    ``c = 1`` is answered without scikit-fuzzy (the centre is the mean; every membership is 1).
    """
    import skfuzzy
    from threadpoolctl import threadpool_limits

    X = _check_samples(X)
    n = len(X)
    c = int(c)
    if not 1 <= c <= n:
        raise ValueError(f"cluster count {c} must be between 1 and the number of samples {n}")
    if not m > 1.0:
        raise ValueError(f"fuzzifier m must exceed 1, got {m}")
    if c == 1:
        centre = X.mean(axis=0, keepdims=True)
        obj = float(((X - centre) ** 2).sum())
        return FcmResult(centre, np.ones((n, 1)), 0, True, 1.0, obj, float("nan"))
    if init_centres is None:
        init_centres = _kmeanspp(X, c, np.random.default_rng(seed))
    init_centres = np.asarray(init_centres, float)
    if init_centres.shape != (c, X.shape[1]):
        raise ValueError(f"init_centres has shape {init_centres.shape}, expected {(c, X.shape[1])}")
    u0 = _memberships_from_centres(X, init_centres, m).T  # (c, n) for skfuzzy
    error = float(tol) * np.sqrt(c * n)
    with threadpool_limits(limits=1):
        cntr, u, _u0, _d, jm, p, fpc = skfuzzy.cmeans(X.T, c, m, error, int(maxiter), init=u0)
    order = np.lexsort(cntr.T[::-1])
    cntr = cntr[order]
    u = u[order].T  # (n, c), samples first
    return FcmResult(
        centres=cntr,
        memberships=u,
        iterations=int(p),
        converged=bool(p < maxiter),
        fpc=float(fpc),
        objective=float(jm[-1]) if len(jm) else float("nan"),
        xie_beni=xie_beni(X, cntr, u, m=m),
    )


def choose_cluster_count(
    X,
    *,
    c_min: int = 1,
    c_max: int | None = None,
    m: float = 2.0,
    seed: int = 0,
    tol: float = 1e-3,
    maxiter: int = 100,
    xb_split: float = XB_SPLIT,
) -> tuple[FcmResult, dict[int, float]]:
    """The cluster count with the smallest Xie-Beni index, and its fit.

    Parameters
    ----------
    X : (n, d) float
    c_min : int
        Smallest count allowed (the number of separate patches). With ``c_min = 1`` the count
        stays 1 unless the best index over ``c >= 2`` is under ``xb_split``.
    c_max : int, optional
        Largest count tried (default ``c_min + 4``); clipped to n.
    xb_split : float
        See :data:`XB_SPLIT`.

    Returns
    -------
    (FcmResult, dict)
        The chosen fit and the index of every count tried (``{c: XB}``, c >= 2).
    """
    X = _check_samples(X)
    n = len(X)
    c_min = max(1, min(int(c_min), n))
    c_max = min(n, c_min + 4 if c_max is None else int(c_max))
    tried: dict[int, float] = {}
    fits: dict[int, FcmResult] = {}
    for c in range(max(2, c_min), c_max + 1):
        fit = fuzzy_cmeans(X, c, m=m, seed=seed, tol=tol, maxiter=maxiter)
        fits[c] = fit
        tried[c] = fit.xie_beni
    if not fits:
        return fuzzy_cmeans(X, c_min, m=m, seed=seed), tried
    best = min(fits, key=lambda c: (tried[c], c))
    if c_min == 1 and not tried[best] < xb_split:
        return fuzzy_cmeans(X, 1, m=m), tried
    return fits[best], tried


# -- patches ------------------------------------------------------------------------------------


def _raster_shape(domain, cells: int) -> tuple[int, int, float]:
    u0, u1, v0, v1 = domain
    size = max(u1 - u0, v1 - v0)
    h = size / cells
    return max(1, int(np.ceil((u1 - u0) / h))), max(1, int(np.ceil((v1 - v0) / h))), h


def _raster_index(uv: np.ndarray, domain, shape, h) -> np.ndarray:
    u0, _, v0, _ = domain
    i = np.clip(((uv[:, 0] - u0) / h).astype(np.int64), 0, shape[0] - 1)
    j = np.clip(((uv[:, 1] - v0) / h).astype(np.int64), 0, shape[1] - 1)
    return i * shape[1] + j


def raster_patches(
    uv: np.ndarray,
    kinds: np.ndarray,
    domain,
    *,
    cells: int = 64,
    min_cells: int = 3,
) -> tuple[np.ndarray, np.ndarray, tuple[int, int], float]:
    """Spatially separate patches of each kind, as connected components on a coarse raster.

    Each raster cell takes the majority kind of its points (cells without points take none);
    patches are the 8-connected components of the cells of one kind. Components of fewer than
    ``min_cells`` cells (specks of noise or features below the raster's resolution) are ignored.

    Parameters
    ----------
    uv : (n, 2) float
        Point parameters, mm.
    kinds : (n,) int
        Kind codes.
    domain : (u0, u1, v0, v1)
    cells : int
        Raster cells along the longer side of the domain (square cells).
    min_cells : int

    Returns
    -------
    point_patch : (n,) int
        Patch id of each point's cell when the cell's kind is the point's kind, else -1.
    patch_kind : (p,) int
        Kind of each patch.
    shape : (int, int)
        Raster shape.
    cell_mm : float
        Raster cell size.
    """
    from scipy import ndimage

    ni, nj, h = _raster_shape(domain, cells)
    shape = (ni, nj)
    flat = _raster_index(uv, domain, shape, h)
    ncell = shape[0] * shape[1]
    counts = np.bincount(flat * 3 + kinds.astype(np.int64), minlength=ncell * 3).reshape(ncell, 3)
    cell_kind = np.where(counts.sum(axis=1) > 0, counts.argmax(axis=1), -1).reshape(shape)
    labels = np.full(shape, -1, np.int64)
    patch_kind: list[int] = []
    for k in range(len(KINDS)):
        lab, nlab = ndimage.label(cell_kind == k, structure=np.ones((3, 3), bool))
        if nlab == 0:
            continue
        sizes = np.bincount(lab.ravel(), minlength=nlab + 1)
        for comp in range(1, nlab + 1):
            if sizes[comp] >= min_cells:
                labels[lab == comp] = len(patch_kind)
                patch_kind.append(k)
    lab_flat = labels.ravel()[flat]
    point_patch = np.where(cell_kind.ravel()[flat] == kinds, lab_flat, -1)
    return point_patch, np.asarray(patch_kind, np.int64), shape, h


# -- all kinds ------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class KindClusters:
    """The clustering of one kind.

    Attributes
    ----------
    kind : str
    n_points : int
        Points of this kind.
    n_samples : int
        Points clustered (a deterministic sub-sample when ``n_points > max_samples``).
    n_patches : int
        Spatially separate patches of the kind (:func:`raster_patches`).
    clusters : int
        The FCM cluster count (0 when the kind has too few points to cluster).
    validity : dict of int -> float
        Xie-Beni index per count tried (empty when the count was given).
    iterations : int
    converged : bool
    fpc : float
    centres_uv : (c, 2) float
        Cluster centres, mm.
    added_uv : (a, 2) float
        Sites added for patches the centres left without a site of their kind, mm.
    memberships : (n_samples, c) float
    sample_index : (n_samples,) int
        Indices of the clustered points into the input arrays.
    """

    kind: str
    n_points: int
    n_samples: int
    n_patches: int
    clusters: int
    validity: dict = field(default_factory=dict)
    iterations: int = 0
    converged: bool = True
    fpc: float = 1.0
    centres_uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    added_uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    memberships: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    sample_index: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    @property
    def sites_uv(self) -> np.ndarray:
        """Centres followed by added sites, (c + a, 2) mm."""
        return np.vstack([self.centres_uv, self.added_uv])


@dataclass(frozen=True, eq=False)
class ClusterSites:
    """Sites of all kinds: the cluster centres plus any added patch sites.

    Attributes
    ----------
    sites_uv : (s, 2) float
        mm, grouped by kind (kind code order), centres before added sites.
    site_kind : (s,) int8
    site_cluster : (s,) int
        Index of the site within its kind (centres first).
    report : tuple of KindClusters
        One per kind present in the input, in kind-code order.
    """

    sites_uv: np.ndarray
    site_kind: np.ndarray
    site_cluster: np.ndarray
    report: tuple


def _subsample(idx: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    if len(idx) <= k:
        return idx
    return np.sort(rng.choice(idx, size=k, replace=False))


def cluster_kinds(
    uv: np.ndarray,
    kinds: np.ndarray,
    domain,
    *,
    clusters: str | int = "auto",
    seed: int = 0,
    max_samples: int = 20000,
    sweep_samples: int = 2000,
    m: float = 2.0,
    min_kind_share: float = 1e-3,
    patch_cells: int = 64,
    cover_patches: bool = True,
    refit_tol: float = 3e-4,
) -> ClusterSites:
    """Fuzzy c-means per kind on the point positions, then one site for every uncovered patch.

    Parameters
    ----------
    uv : (n, 2) float
        Point parameters, mm.
    kinds : (n,) int
        Kind codes (:data:`freeseg_cad.constants.KINDS`).
    domain : (u0, u1, v0, v1)
    clusters : "auto" or int
        ``"auto"``: per kind by the Xie-Beni index (module docstring); an int: that many clusters
        per kind (fewer when the kind has fewer samples).
    seed : int
        Seeds the sub-sampling and the initialisation; equal seeds give equal results.
    max_samples : int
        Largest number of points clustered per kind.
    sweep_samples : int
        Largest number of points used to compare cluster counts under ``"auto"``.
    m : float
        Fuzzifier.
    min_kind_share : float
        A kind with fewer than ``max(3, min_kind_share * n)`` points gets no cluster (its points
        fall in the cells of the other kinds' sites).
    patch_cells : int
        Raster resolution of :func:`raster_patches` along the longer side (fewer when the points
        are sparser: a cell is at least twice the mean point spacing).
    cover_patches : bool
        Add a site for every patch left without one of its kind (module docstring).
    refit_tol : float
        Stop test (RMS membership change) of the fit on the whole sub-sample; 3e-4 leaves the
        centres within ~0.1-0.3 mm of the converged ones on the workpieces at a fraction of the
        iterations of 1e-4 (measured: 76 -> ~30 for the concave kind of ``paper``).

    Returns
    -------
    ClusterSites
    """
    uv = np.asarray(uv, float)
    kinds = np.asarray(kinds).astype(np.int64)
    n = len(uv)
    if uv.shape != (n, 2) or kinds.shape != (n,):
        raise ValueError(f"uv must be (n, 2) and kinds (n,), got {uv.shape} and {kinds.shape}")
    if n == 0:
        raise ValueError("no points to cluster")
    if clusters != "auto":
        if isinstance(clusters, bool) or not isinstance(clusters, (int, np.integer)) or clusters < 1:
            raise ValueError(f"clusters must be 'auto' or a positive int, got {clusters!r}")
    u0, u1, v0, v1 = domain
    scale = max(u1 - u0, v1 - v0)
    origin = np.array([u0, v0])
    feats = (uv - origin) / scale

    # raster cells at least twice the mean point spacing, so a regular grid of points leaves no
    # empty rows of cells that would cut a patch into stripes
    spacing = np.sqrt((u1 - u0) * (v1 - v0) / n)
    cells = int(max(1, min(patch_cells, np.floor(scale / (2.0 * spacing)))))
    point_patch, patch_kind, rshape, cell_mm = raster_patches(uv, kinds, domain, cells=cells)
    min_points = max(3, int(np.ceil(min_kind_share * n)))

    opts = dict(
        clusters=clusters,
        seed=seed,
        max_samples=max_samples,
        sweep_samples=sweep_samples,
        m=m,
        refit_tol=refit_tol,
    )
    fits: dict[int, dict] = {}
    for k in range(len(KINDS)):
        idx = np.flatnonzero(kinds == k)
        if len(idx):
            fits[k] = _fit_kind(feats[idx], idx, k, int((patch_kind == k).sum()), min_points, **opts)
    centres = {k: f["fit"].centres * scale + origin for k, f in fits.items() if "fit" in f}
    added: dict[int, list] = {k: [] for k in fits}
    if cover_patches and len(patch_kind) and centres:
        _cover_patches(uv, kinds, domain, centres, added, point_patch, patch_kind, rshape, cell_mm, seed)
    return _collect(uv, kinds, fits, centres, added)


def _fit_kind(
    Xk,
    idx,
    k: int,
    n_patches: int,
    min_points: int,
    *,
    clusters,
    seed,
    max_samples,
    sweep_samples,
    m,
    refit_tol,
) -> dict:
    """The FCM fit of one kind's points ``Xk`` (normalised features, indices ``idx``), as a dict."""
    info = dict(kind=KINDS[k], n_points=len(idx), n_patches=n_patches)
    if len(idx) < min_points:
        return dict(info, n_samples=0, clusters=0)
    rng = np.random.default_rng([seed, k])
    pick = _subsample(np.arange(len(idx)), max_samples, rng)
    sample, Xs = idx[pick], Xk[pick]
    tried: dict[int, float] = {}
    if clusters == "auto":
        sweep = _subsample(np.arange(len(sample)), sweep_samples, rng)
        chosen, tried = choose_cluster_count(Xs[sweep], c_min=max(1, n_patches), m=m, seed=seed)
        c = len(chosen.centres)
        fit = (
            fuzzy_cmeans(Xs, c, m=m, seed=seed, tol=refit_tol, init_centres=chosen.centres) if c > 1 else None
        )
        fit = fit or fuzzy_cmeans(Xs, 1, m=m)
    else:
        c = min(int(clusters), len(sample))
        fit = fuzzy_cmeans(Xs, c, m=m, seed=seed, tol=refit_tol)
    return dict(info, n_samples=len(sample), clusters=c, validity=tried, fit=fit, sample=sample)


def _cover_patches(uv, kinds, domain, centres, added, point_patch, patch_kind, rshape, cell_mm, seed) -> None:
    """Give every patch a site of its kind: one at its deepest badly served cell, a few rounds (in place)."""
    from scipy import ndimage
    from scipy.spatial import cKDTree

    rng = np.random.default_rng([seed, 99])
    check = _subsample(np.flatnonzero(point_patch >= 0), 50_000, rng)
    for _round in range(3):
        s_uv = np.vstack([np.vstack([centres[k], *added[k]]) if added[k] else centres[k] for k in centres])
        s_kind = np.concatenate([np.full(len(centres[k]) + len(added[k]), k) for k in centres])
        _, near = cKDTree(s_uv).query(uv[check])
        ok = s_kind[near] == kinds[check]
        new = 0
        for p in range(len(patch_kind)):
            sel = point_patch[check] == p
            if not sel.any() or ok[sel].mean() >= 0.5 or patch_kind[p] not in centres:
                continue
            bad = check[sel][~ok[sel]]
            cells = _raster_index(uv[bad], domain, rshape, cell_mm)
            mask = np.zeros(rshape[0] * rshape[1], bool)
            mask[cells] = True
            depth = ndimage.distance_transform_edt(np.pad(mask.reshape(rshape), 1))[1:-1, 1:-1]
            best = int(np.argmax(depth.ravel()))
            added[int(patch_kind[p])].append(uv[bad[cells == best]].mean(axis=0)[None, :])
            new += 1
        if new == 0:
            break


def _collect(uv, kinds, fits: dict, centres: dict, added: dict) -> ClusterSites:
    """The sites of all kinds and the per-kind report."""
    report = []
    sites, site_kind, site_cluster = [], [], []
    for k, f in fits.items():
        fit = f.get("fit")
        kc = KindClusters(
            kind=f["kind"],
            n_points=f["n_points"],
            n_samples=f["n_samples"],
            n_patches=f["n_patches"],
            clusters=f["clusters"],
            validity=f.get("validity", {}),
            iterations=fit.iterations if fit else 0,
            converged=fit.converged if fit else True,
            fpc=fit.fpc if fit else 1.0,
            centres_uv=centres.get(k, np.zeros((0, 2))),
            added_uv=np.vstack(added[k]) if added.get(k) else np.zeros((0, 2)),
            memberships=fit.memberships if fit else np.zeros((0, 0)),
            sample_index=f.get("sample", np.zeros(0, np.int64)),
        )
        report.append(kc)
        sites.append(kc.sites_uv)
        site_kind.append(np.full(len(kc.sites_uv), k, np.int8))
        site_cluster.append(np.arange(len(kc.sites_uv)))
    if sum(len(s) for s in sites) == 0:
        # every kind too small to cluster: one site at the centroid, of the majority kind
        k = int(np.bincount(kinds, minlength=len(KINDS)).argmax())
        return ClusterSites(
            uv.mean(axis=0)[None, :], np.array([k], np.int8), np.zeros(1, np.int64), tuple(report)
        )
    return ClusterSites(
        np.vstack(sites), np.concatenate(site_kind), np.concatenate(site_cluster), tuple(report)
    )
