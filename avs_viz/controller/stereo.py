"""Uncalibrated stereo rectification from point correspondences (paper Sec. 2.3, 3).

The paper "virtually parallels" two verged cameras from 8 point correspondences [5]: the
fundamental matrix ``F`` (8-point algorithm), then one rectifying homography per image
(Hartley's method). After rectification a stationary point seen at ``x_l`` and ``x_r``
has one row ``y`` in both images and the disparity ``d = x_l - x_r`` of eq. (14).

A rigid rig has one ``F`` at every pose, so :meth:`StereoRectifier.from_views` pools the
marks seen at several poses (the exploration's) and fits ``F`` robustly over the pool
(LMedS, then least squares on the inliers); :meth:`StereoRectifier.from_correspondences`
is the one-view case. Under 1-3 px of pixel noise one view of 8-17 marks is refused for
most seeds, mostly with the epipole estimated inside the image; the pooled views of the
exploration are not (``bench/calibration/run.py``, ``docs/calibration.md``).

Conventions (pixels, OpenCV axes: x right, y down):

.. math::

    \\tilde{x}_r^T F \\tilde{x}_l = 0, \\qquad
    H_r^{-T} F H_l^{-1} \\propto [e_1]_\\times =
    \\begin{bmatrix} 0 & 0 & 0 \\\\ 0 & 0 & -1 \\\\ 0 & 1 & 0 \\end{bmatrix}

The second identity is what "rectified" means: ``x_r'^T [e1]_x x_l' = y_l' - y_r'``. It is
built here *exactly* in double precision (rows agree to ~1e-11 px on noise-free points):

- ``F`` comes from a normalised 8-point fit solved by SVD in numpy. OpenCV's
  ``FM_8POINT`` leaves an epipolar residual of ~1e-6 on noise-free points (measured with
  OpenCV 5.1), which is what limited an earlier measurement to 1e-4..1e-2 px of row
  disagreement; given an exact ``F``, ``cv2.stereoRectifyUncalibrated`` itself is exact to
  ~1e-11 px on a verged rig.
- ``H_right`` is Hartley's ``T^-1 G R T``: move the image centre to the origin, rotate the
  epipole onto the x axis (the rotation nearest the identity, so the image is never
  flipped), send it to infinity. The epipole is kept homogeneous, so a parallel rig (epipole
  already at infinity) is handled exactly; ``cv2.stereoRectifyUncalibrated`` divides by the
  epipole's last coordinate and loses rows by ~1e-4 px when the rig is nearly parallel.
- ``H_left`` is *derived* from ``F`` and ``H_right``: with ``G = H_r^{-T} F``, whose first
  row vanishes because ``H_r`` sends the epipole to ``e_1``, the rows 2 and 3 of ``H_left``
  are ``G[2]`` and ``-G[1]``, so the rectified form holds to rounding. Row 1 (the left
  rectified x) is free; as in Hartley (1999) it minimises the spread of the disparities
  of the calibration points.

Disparity gauge: uncalibrated rectification cannot know which disparity means "at
infinity"; any constant added to the left rectified x is as valid as any other (the
rectified frame is only projective, METHOD.md Sec. 2). Hartley's fit centres the
disparities on zero, which would put the plane ``d = 0`` through the scene and make
``1/d`` (eq. 14) explode. Here the left x is shifted so that the calibration points have
a mean disparity of at least ``disparity_px`` (default: 5 % of the image width) and each at
least half of it: points in front of the rig get ``d > 0``, like a parallel rig's
``d = f b / Z`` for a left camera at -x. Neither homography is ever mirrored (Hartley's
rotation is the one nearest the identity), so the "flip x if d < 0" fix is never needed.
With the default, the rectified disparities of a verged rig are of the order of those of
the calibrated parallel rig (~22 px at 1.5 m for f = 324 px, b = 0.1 m), not the raw
vergence-shifted ones (about -5 px there). The choice changes nothing for the
``projective`` transition model, which is exact in any rectified frame.

One concept, one file (and over 500 lines for it): the rectifier is one object whose parts,
the robust fundamental matrix, the homographies, their checks and the pooled fit over views,
share its state and its failure modes.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import RectificationError
from .checks import all_finite

METHODS = ("auto", "8point", "ransac", "lmeds")

# An 8-point design matrix whose 8th singular value is this small (relative to the first)
# has a null space of dimension > 1: the correspondences admit a family of F.
_RANK_TOL = 1e-9


def _as_points(name: str, pts) -> np.ndarray:
    """Validate an (N, 2) array of pixel coordinates, returned as float64."""
    a = np.asarray(pts, dtype=float)
    if a.ndim != 2 or a.shape[1] != 2:
        raise RectificationError(f"{name} must have shape (N, 2), got {a.shape}")
    if not all_finite(a):
        raise RectificationError(f"{name} contains non-finite values (NaN or inf)")
    return a


def _image_size(image_size) -> tuple[int, int]:
    """Validated ``(width, height)`` [px]."""
    width, height = (int(v) for v in image_size)
    if width <= 0 or height <= 0:
        raise RectificationError(f"image_size must be positive, got {image_size}")
    return width, height


def _disparity(disparity_px: float | None, image_size: tuple[int, int]) -> float:
    """The disparity gauge [px]: ``disparity_px``, default 5 % of the width; must be > 0."""
    if disparity_px is None:
        disparity_px = 0.05 * image_size[0]
    if not disparity_px > 0.0:
        raise RectificationError(f"disparity_px must be > 0, got {disparity_px}")
    return float(disparity_px)


def _hartley_normaliser(p: np.ndarray) -> np.ndarray:
    """Similarity moving the centroid of ``p`` (N, 2) to 0 and the mean distance to sqrt(2)."""
    c = p.mean(axis=0)  # (2,)
    mean_dist = np.sqrt(((p - c) ** 2).sum(axis=1)).mean()
    if mean_dist <= 0.0:
        raise RectificationError("all points coincide: the configuration is degenerate")
    s = np.sqrt(2.0) / mean_dist
    return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])


#: ``[x'_l, y'_l, x'_r, y'_r] @ _TO_XYD = (x'_l, (y'_l + y'_r) / 2, x'_l - x'_r)`` (eq. 14), (4, 3)
_TO_XYD = np.array([[1.0, 0.0, 1.0], [0.0, 0.5, 0.0], [0.0, 0.0, -1.0], [0.0, 0.5, 0.0]])
#: ``(x, y, d) @ _FROM_XYD = [x, y, x - d, y]``: the rectified point in each image (eq. 25), (3, 4)
_FROM_XYD = np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0], [0.0, 0.0, -1.0, 0.0]])


def _pair(H_left: np.ndarray, H_right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two homographies as one affine map of stacked points: ``A`` (4, 6), ``b`` (6,) with
    ``[x_l, y_l, x_r, y_r] @ A + b = [H_l (x_l, y_l, 1), H_r (x_r, y_r, 1)]``."""
    A = np.zeros((4, 6))
    A[:2, :3] = H_left[:, :2].T
    A[2:, 3:] = H_right[:, :2].T
    return A, np.concatenate([H_left[:, 2], H_right[:, 2]])


def _apply_pair(A: np.ndarray, b: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``[x_l, y_l, x_r, y_r]`` (N, 4) through the homography pair ``(A, b)`` of :func:`_pair`,
    each divided by its third coordinate, (N, 4); a point sent to infinity gives inf or NaN."""
    h = (p @ A + b).reshape(-1, 2, 3)  # (N, 2, 3) homogeneous, left and right
    return (h[:, :, :2] / h[:, :, 2:]).reshape(-1, 4)


def _homogeneous(p: np.ndarray) -> np.ndarray:
    return np.column_stack([p, np.ones(len(p))])  # (N, 3)


def _apply_h(H: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Apply a 3x3 homography to (N, 2) points: :math:`\\tilde{x}' \\sim H \\tilde{x}`, (N, 2).

    A point that ``H`` sends to the line at infinity comes back inf or NaN.
    """
    q = p @ H[:, :2].T + H[:, 2]  # (N, 3)
    return q[:, :2] / q[:, 2:3]


def fundamental_8point(pts_left: np.ndarray, pts_right: np.ndarray) -> np.ndarray:
    """Normalised 8-point estimate of ``F`` (Hartley 1997), least squares over all points.

    Solves ``min ||A f||`` with ``|f| = 1`` by SVD in Hartley-normalised coordinates, enforces
    rank 2, and denormalises: :math:`F = T_r^T F_n T_l`, so that
    :math:`\\tilde{x}_r^T F \\tilde{x}_l = 0`. Exact (to rounding) for noise-free points.

    Args:
        pts_left, pts_right: corresponding pixels, (N, 2) each, N >= 8.

    Returns:
        ``F`` (3, 3), unit Frobenius norm.

    Raises:
        RectificationError: fewer than 8 points, or the points admit more than one F
            (e.g. all on one plane: then any ``F = [e']_x H`` fits).
    """
    pl = _as_points("pts_left", pts_left)
    pr = _as_points("pts_right", pts_right)
    if pl.shape != pr.shape:
        raise RectificationError(f"pts_left {pl.shape} and pts_right {pr.shape} differ in shape")
    if len(pl) < 8:
        raise RectificationError(f"the 8-point algorithm needs >= 8 correspondences, got {len(pl)}")
    T_l = _hartley_normaliser(pl)
    T_r = _hartley_normaliser(pr)
    a = _homogeneous(pl) @ T_l.T  # (N, 3)
    b = _homogeneous(pr) @ T_r.T  # (N, 3)
    A = (b[:, :, None] * a[:, None, :]).reshape(len(pl), 9)  # (N, 9): row = vec(x_r x_l^T)
    # the thin SVD from 9 rows on: the full one builds an (N, N) U, ~0.1 s for a pool of 600 points
    _, S, Vt = np.linalg.svd(A, full_matrices=len(A) < 9)  # Vt (9, 9)
    if S[7] <= _RANK_TOL * S[0]:
        raise RectificationError(
            "degenerate correspondences: they admit a family of fundamental matrices "
            "(all points on one plane, or on a critical surface); use points at several depths"
        )
    F_n = Vt[-1].reshape(3, 3)
    U, s, Vt_f = np.linalg.svd(F_n)
    if s[1] <= _RANK_TOL * s[0]:
        raise RectificationError("estimated F has rank < 2: degenerate configuration")
    F_n = (U * np.array([s[0], s[1], 0.0])) @ Vt_f
    F = T_r.T @ F_n @ T_l
    return F / np.linalg.norm(F)


def fundamental_affine(pts_left: np.ndarray, pts_right: np.ndarray) -> np.ndarray:
    """Gold-standard affine fundamental matrix (Hartley & Zisserman, Alg. 14.1), (3, 3).

    The affine camera's epipolar constraint is linear in the stacked point
    :math:`X = (x_l, y_l, x_r, y_r)`: :math:`n \\cdot (X - \\bar{X}) = 0`, with ``n`` the
    direction of least spread of the centred points (the last right-singular vector), which
    minimises the geometric (orthogonal) distance. Then

    .. math::

        F_A = \\begin{bmatrix} 0 & 0 & n_3 \\\\ 0 & 0 & n_4 \\\\ n_1 & n_2 & -n \\cdot \\bar{X}
        \\end{bmatrix}, \\qquad \\tilde{x}_r^T F_A \\tilde{x}_l = n \\cdot (X - \\bar{X})

    Both epipoles lie at infinity, so its rectification never tears the image; it leaves out
    the perspective (a verged rig's epipoles at ~``f / tan(toe)``).

    Args:
        pts_left, pts_right: corresponding pixels, (N, 2) each, N >= 4.

    Returns:
        ``F_A`` (3, 3), unit Frobenius norm.
    """
    X = np.hstack([_as_points("pts_left", pts_left), _as_points("pts_right", pts_right)])  # (N, 4)
    if len(X) < 4:
        raise RectificationError(f"the affine fundamental matrix needs >= 4 correspondences, got {len(X)}")
    mean = X.mean(axis=0)  # (4,)
    _, _, Vt = np.linalg.svd(X - mean, full_matrices=False)
    n = Vt[-1]  # (4,)
    F = np.array([[0.0, 0.0, n[2]], [0.0, 0.0, n[3]], [n[0], n[1], -n @ mean]])
    return F / np.linalg.norm(F)


def sampson_distance(F: np.ndarray, pts_left: np.ndarray, pts_right: np.ndarray) -> np.ndarray:
    """First-order geometric distance of correspondences to the epipolar geometry, (N,) [px].

    .. math::

        \\frac{|\\tilde{x}_r^T F \\tilde{x}_l|}
        {\\sqrt{(F\\tilde{x}_l)_1^2 + (F\\tilde{x}_l)_2^2
               + (F^T\\tilde{x}_r)_1^2 + (F^T\\tilde{x}_r)_2^2}}
    """
    xl = _homogeneous(pts_left)
    xr = _homogeneous(pts_right)
    Fxl = xl @ F.T  # (N, 3)
    Ftxr = xr @ F  # (N, 3)
    num = np.abs((xr * Fxl).sum(axis=1))
    den = np.sqrt(Fxl[:, 0] ** 2 + Fxl[:, 1] ** 2 + Ftxr[:, 0] ** 2 + Ftxr[:, 1] ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0.0, num / den, np.inf)


def _refit_inliers(
    pl: np.ndarray, pr: np.ndarray, inliers: np.ndarray, threshold_px: float
) -> tuple[np.ndarray, np.ndarray]:
    """Alternate 8-point least-squares refits and re-classification until the set is stable."""
    for _ in range(10):
        if inliers.sum() < 8:
            raise RectificationError(f"only {int(inliers.sum())} inliers; the 8-point refit needs 8")
        F = fundamental_8point(pl[inliers], pr[inliers])
        new = sampson_distance(F, pl, pr) <= threshold_px
        if np.array_equal(new, inliers):
            break
        inliers = new
    if inliers.sum() < 8:
        raise RectificationError(f"only {int(inliers.sum())} inliers; the 8-point refit needs 8")
    return fundamental_8point(pl[inliers], pr[inliers]), inliers


def _lmeds_threshold(dist: np.ndarray) -> float:
    """Inlier threshold 2.5 sigma from the median distance (Rousseeuw & Leroy's robust scale).

    The floor of 1e-6 px keeps noise-free inliers in (their distances are ~1e-12 px).
    """
    sigma = 1.4826 * (1.0 + 5.0 / max(len(dist) - 8, 1)) * float(np.median(dist))
    return max(2.5 * sigma, 1e-6)


def _sample_consensus(
    pl: np.ndarray, pr: np.ndarray, method: str, threshold_px: float, max_iters: int = 2000
) -> tuple[np.ndarray, np.ndarray]:
    """RANSAC (max inliers) or LMedS (min median distance) over minimal 8-point samples.

    Own implementation rather than ``cv2.findFundamentalMat``: OpenCV's 7-point minimal
    solver can keep a spurious root that fits its 7 samples exactly, and on 9-12 noise-free
    points OpenCV's RANSAC and LMedS then reported only 7 inliers. The 8-point sample has one
    solution; a seeded generator keeps calibration deterministic.
    """
    n = len(pl)
    rng = np.random.default_rng(0)
    best_score, best_dist = -np.inf, None
    iters, i = max_iters, 0
    while i < iters:
        i += 1
        idx = rng.choice(n, 8, replace=False)
        try:
            F = fundamental_8point(pl[idx], pr[idx])
        except RectificationError:
            continue  # degenerate sample
        dist = sampson_distance(F, pl, pr)
        if method == "ransac":
            score = float((dist <= threshold_px).sum())
        else:
            score = -float(np.median(dist))
        if score > best_score:
            best_score, best_dist = score, dist
            # adaptive count: 99.9 % confidence of one outlier-free sample at the inlier
            # fraction seen so far (for LMedS: within its robust threshold)
            thr = threshold_px if method == "ransac" else _lmeds_threshold(dist)
            w = float((dist <= thr).mean())
            if w >= 1.0:
                break
            if w > 0.0:
                iters = min(max_iters, int(np.ceil(np.log(1e-3) / np.log1p(-(w**8)))))
    if best_dist is None:
        raise RectificationError("every 8-point sample was degenerate: points (nearly) coplanar")
    if method == "lmeds":
        threshold_px = _lmeds_threshold(best_dist)
    return _refit_inliers(pl, pr, best_dist <= threshold_px, threshold_px)


def _estimate_fundamental(
    pl: np.ndarray, pr: np.ndarray, method: str, threshold_px: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(F, inliers)`` by the chosen method (see :meth:`StereoRectifier.from_correspondences`)."""
    n = len(pl)
    if method == "8point" or (method == "auto" and n == 8):
        return fundamental_8point(pl, pr), np.ones(n, dtype=bool)
    if method == "auto":
        F = fundamental_8point(pl, pr)
        if (sampson_distance(F, pl, pr) <= threshold_px).all():
            return F, np.ones(n, dtype=bool)  # no outlier: the least-squares fit is best
        method = "ransac"
    return _sample_consensus(pl, pr, method, threshold_px)


def _homography_parallax(pl: np.ndarray, pr: np.ndarray) -> float:
    """Max transfer error [px] of the best homography ``x_r ~ H x_l`` (normalised DLT).

    Small when the points are (nearly) coplanar or the cameras share a centre: then the
    correspondences carry no information about F beyond noise.
    """
    T_l = _hartley_normaliser(pl)
    T_r = _hartley_normaliser(pr)
    a = _homogeneous(pl) @ T_l.T  # (N, 3)
    b = _homogeneous(pr) @ T_r.T  # (N, 3)
    n = len(pl)
    A = np.zeros((2 * n, 9))
    A[0::2, 3:6] = -a
    A[0::2, 6:9] = b[:, 1:2] * a
    A[1::2, 0:3] = a
    A[1::2, 6:9] = -b[:, 0:1] * a
    _, _, Vt = np.linalg.svd(A, full_matrices=False)
    H = np.linalg.inv(T_r) @ Vt[-1].reshape(3, 3) @ T_l
    with np.errstate(divide="ignore", invalid="ignore"):
        err = np.linalg.norm(_apply_h(H, pl) - pr, axis=1)
    return float(np.nanmax(err)) if np.isfinite(err).any() else np.inf


def _right_homography(F: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """Hartley's rectifying homography ``H_r = T^-1 G R T`` of the right image.

    ``e_r`` (the left camera centre seen in the right image, ``F^T e_r = 0``) is moved to
    the point at infinity ``(rho, 0, 0)``: ``T`` moves the image centre to the origin, ``R``
    rotates the epipole onto the x axis (angle in (-90, 90] deg, nearest the identity), and
    :math:`G = [[1,0,0],[0,1,0],[-e_3/\\rho,0,1]]` sends ``(rho, 0, e_3)`` to infinity while
    being the identity to first order at the centre.
    """
    w, h = image_size
    cx, cy = 0.5 * w, 0.5 * h
    U, _, _ = np.linalg.svd(F)
    e_r = U[:, 2]  # (3,) left null vector: e_r^T F = 0
    T = np.array([[1.0, 0.0, -cx], [0.0, 1.0, -cy], [0.0, 0.0, 1.0]])
    e = T @ e_r
    phi = np.arctan2(e[1], e[0])
    if phi > 0.5 * np.pi:
        phi -= np.pi
    elif phi <= -0.5 * np.pi:
        phi += np.pi
    c, s = np.cos(phi), np.sin(phi)
    R = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    e_rot = R @ e  # (rho, ~0, e3)
    rho = e_rot[0]
    half_diag = 0.5 * np.hypot(w, h)
    if abs(rho) <= abs(e_rot[2]) * half_diag:
        raise RectificationError(
            "the epipole lies inside the image (cameras one behind the other, or a bad F): "
            "projective rectification would tear the image"
        )
    G = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-e_rot[2] / rho, 0.0, 1.0]])
    T_inv = np.array([[1.0, 0.0, cx], [0.0, 1.0, cy], [0.0, 0.0, 1.0]])
    return T_inv @ G @ R @ T


def _left_homography(
    F: np.ndarray,
    H_right: np.ndarray,
    pl: np.ndarray,
    pr: np.ndarray,
    image_size: tuple[int, int],
    disparity_px: float,
) -> np.ndarray:
    """The left homography matched to ``H_right`` (Hartley 1999, Sec. 5-6), exactly.

    With :math:`G = H_r^{-T} F` (first row ~0), rows 2 and 3 of ``H_l`` are ``G[2]`` and
    ``-G[1]``, which makes :math:`[e_1]_\\times H_l = G` and hence
    :math:`H_r^{-T} F H_l^{-1} = [e_1]_\\times`. Row 1 ``h1`` (any 3-vector) solves
    :math:`\\min \\sum_i (h_1 \\cdot \\tilde{x}_{l,i} / w_i - x'_{r,i})^2` (minimal disparity
    spread), then the gauge shift ``h1 += delta * h3`` sets the disparities (module docstring).
    """
    G = np.linalg.inv(H_right).T @ F
    h2, h3 = G[2].copy(), -G[1].copy()
    w, h = image_size
    centre = np.array([0.5 * w, 0.5 * h, 1.0])
    if h3 @ centre < 0.0:
        h2, h3 = -h2, -h3
    xl = _homogeneous(pl)  # (N, 3)
    w_l = xl @ h3  # (N,)
    x_r_rect = _apply_h(H_right, pr)[:, 0]  # (N,)
    D = xl / w_l[:, None]  # (N, 3)
    h1, *_ = np.linalg.lstsq(D, x_r_rect, rcond=None)
    d0 = D @ h1 - x_r_rect  # (N,) disparities, mean ~0
    delta = max(disparity_px - d0.mean(), 0.5 * disparity_px - d0.min())
    h1 = h1 + delta * h3
    H_l = np.vstack([h1, h2, h3])
    return H_l / (H_l[2] @ centre)


@dataclass(frozen=True, eq=False)
class StereoRectifier:
    """Rectifying homographies of an uncalibrated stereo pair (paper Sec. 2.3, 3).

    Build it with :meth:`from_correspondences`. Rectified coordinates of a correspondence
    ``(x_l, x_r)``: :math:`(x, y, d) = (x'_l, (y'_l + y'_r)/2, x'_l - x'_r)` with
    :math:`\\tilde{x}'_l \\sim H_l \\tilde{x}_l`, :math:`\\tilde{x}'_r \\sim H_r \\tilde{x}_r`
    (eq. 14: ``d = 1 / s_bar``). Rectified coordinates are close to pixels.

    Attributes:
        F: fundamental matrix, (3, 3), :math:`\\tilde{x}_r^T F \\tilde{x}_l = 0`.
        H_left, H_right: rectifying homographies, (3, 3) each.
        image_size: ``(width, height)`` [px].
        calibration_residual_px: max ``|y'_l - y'_r|`` over the calibration inliers [px].
        inliers: which calibration correspondences were used, (N,) bool (None if unknown).
    """

    F: np.ndarray
    H_left: np.ndarray
    H_right: np.ndarray
    image_size: tuple[int, int]
    calibration_residual_px: float
    inliers: np.ndarray | None = None
    _H_left_inv: np.ndarray = field(init=False, repr=False)
    _H_right_inv: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("F", "H_left", "H_right", "inliers"):
            value = getattr(self, name)
            if value is None:
                continue
            a = np.array(value, dtype=bool if name == "inliers" else float)  # private copy, read-only
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        for name in ("H_left", "H_right"):
            H = getattr(self, name)
            if H.shape != (3, 3) or not np.isfinite(H).all():
                raise RectificationError(f"{name} must be a finite (3, 3) matrix")
            if np.linalg.cond(H) > 1e12:
                raise RectificationError(f"{name} is singular: rectification failed")
            H_inv = np.linalg.inv(H)
            H_inv.setflags(write=False)
            object.__setattr__(self, f"_{name}_inv", H_inv)
        object.__setattr__(self, "_forward_pair", _pair(self.H_left, self.H_right))  # not fields
        object.__setattr__(self, "_inverse_pair", _pair(self._H_left_inv, self._H_right_inv))

    def _checked_pixels(self, pts_left, pts_right) -> np.ndarray:
        """Validated ``[x_l, y_l, x_r, y_r]`` (N, 4) of two (N, 2) point arrays."""
        pl = _as_points("pts_left", pts_left)
        pr = _as_points("pts_right", pts_right)
        if pr.shape != pl.shape:
            raise RectificationError(f"pts_left {pl.shape} and pts_right {pr.shape} differ in shape")
        return np.concatenate((pl, pr), axis=1)

    def xyd(self, pixels: np.ndarray) -> np.ndarray:
        """Rectified ``(x, y, d)`` (eq. 14) of stacked correspondences ``[x_l, y_l, x_r, y_r]``,
        (N, 4) -> (N, 3), without checking the values: a row with a NaN, or one that a
        homography sends to infinity, gives a non-finite row. The per-tick form of
        :meth:`rectify` for callers that validate their own input.

        .. math:: (x, y, d) = (x'_l, (y'_l + y'_r) / 2, x'_l - x'_r), \\quad
            \\tilde{x}'_l \\sim H_l \\tilde{x}_l, \\; \\tilde{x}'_r \\sim H_r \\tilde{x}_r
        """
        if pixels.ndim != 2 or pixels.shape[1] != 4:
            raise RectificationError(f"pixels must have shape (N, 4) of [x_l, y_l, x_r, y_r], got {pixels.shape}")
        with np.errstate(divide="ignore", invalid="ignore"):
            return _apply_pair(*self._forward_pair, pixels) @ _TO_XYD

    def pixels(self, xyd: np.ndarray) -> np.ndarray:
        """Original pixels ``[x_l, y_l, x_r, y_r]``, (N, 4), of rectified ``(x, y, d)``, (N, 3),
        without checking the values: the per-tick form of :meth:`unrectify` (eq. 25).

        .. math:: \\tilde{x}_l \\sim H_l^{-1} (x, y, 1), \\quad \\tilde{x}_r \\sim H_r^{-1} (x - d, y, 1)
        """
        if xyd.ndim != 2 or xyd.shape[1] != 3:
            raise RectificationError(f"xyd must have shape (N, 3), got {xyd.shape}")
        with np.errstate(divide="ignore", invalid="ignore"):
            return _apply_pair(*self._inverse_pair, xyd @ _FROM_XYD)

    def rectify(self, pts_left, pts_right) -> np.ndarray:
        """Rectified ``(x, y, d)`` of correspondences (eq. 14).

        Args:
            pts_left, pts_right: pixels in the original images, (N, 2) each.

        Returns:
            (N, 3): ``x = x'_l``, ``y = (y'_l + y'_r) / 2``, ``d = x'_l - x'_r`` [rectified px].
        """
        return self.xyd(self._checked_pixels(pts_left, pts_right))

    def row_residual(self, pts_left, pts_right) -> np.ndarray:
        """``|y'_l - y'_r|`` of correspondences, (N,) [rectified px]; 0 on the epipolar geometry."""
        px = self._checked_pixels(pts_left, pts_right)
        return np.abs(_apply_h(self.H_left, px[:, :2])[:, 1] - _apply_h(self.H_right, px[:, 2:])[:, 1])

    def unrectify(self, xyd) -> tuple[np.ndarray, np.ndarray]:
        """Original pixels of rectified points (inverse of :meth:`rectify`, eq. 25).

        Left: :math:`H_l^{-1} (x, y, 1)`; right: :math:`H_r^{-1} (x - d, y, 1)`.

        Args:
            xyd: rectified ``(x, y, d)``, (N, 3).

        Returns:
            ``(pts_left, pts_right)``: (N, 2) each [px].
        """
        q = np.asarray(xyd, dtype=float)
        if q.ndim != 2 or q.shape[1] != 3:
            raise RectificationError(f"xyd must have shape (N, 3), got {q.shape}")
        px = self.pixels(q)
        return px[:, :2], px[:, 2:]

    @classmethod
    def from_correspondences(
        cls,
        pts_left,
        pts_right,
        image_size: tuple[int, int] = (640, 480),
        method: str = "auto",
        *,
        max_residual_px: float = 1.0,
        min_parallax_px: float = 0.1,
        ransac_threshold_px: float = 1.0,
        disparity_px: float | None = None,
    ) -> StereoRectifier:
        """Estimate ``F`` and the rectifying homographies from >= 8 correspondences.

        Args:
            pts_left, pts_right: corresponding pixels of stationary points, (N, 2) each.
            image_size: ``(width, height)`` [px].
            method: ``"8point"`` (least squares over all points), ``"ransac"`` or
                ``"lmeds"`` (consensus over 8-point samples selects the inliers, then
                8-point least-squares refits on them), ``"auto"`` (``"8point"`` for exactly
                8 points; otherwise the least-squares fit over all points if every point is
                within ``ransac_threshold_px`` of it, else ``"ransac"``).
            max_residual_px: largest accepted ``|y'_l - y'_r|`` on the calibration inliers.
            min_parallax_px: if one homography explains every correspondence to within this
                [px], the points are (nearly) coplanar and F is not determined.
            ransac_threshold_px: inlier (Sampson) distance to the epipolar geometry [px] for
                ``"ransac"`` and ``"auto"``; ``"lmeds"`` derives its own from the median.
            disparity_px: least mean rectified disparity of the calibration points (the
                disparity gauge, see the module docstring); default 5 % of the width.

        Raises:
            RectificationError: fewer than 8 points, shape mismatch, non-finite values,
                unknown method, degenerate (coplanar) points, failed rectification, or a
                calibration residual above ``max_residual_px``.
        """
        pl = _as_points("pts_left", pts_left)
        pr = _as_points("pts_right", pts_right)
        if pl.shape != pr.shape:
            raise RectificationError(f"pts_left {pl.shape} and pts_right {pr.shape} differ in shape")
        n = len(pl)
        if n < 8:
            raise RectificationError(f"rectification needs >= 8 correspondences, got {n}")
        if method not in METHODS:
            raise RectificationError(f"unknown method {method!r}; expected one of {METHODS}")
        image_size = _image_size(image_size)
        width, height = image_size
        size = np.array(image_size)
        outside = ((pl < 0) | (pl > size) | (pr < 0) | (pr > size)).any(axis=1)
        if outside.any():
            warnings.warn(
                f"{int(outside.sum())} calibration point(s) lie outside the {width}x{height} image",
                stacklevel=2,
            )
        disparity_px = _disparity(disparity_px, image_size)

        F, inliers = _estimate_fundamental(pl, pr, method, ransac_threshold_px)
        rect, residual = cls._from_fundamental(
            F, pl[inliers], pr[inliers], image_size, disparity_px, min_parallax_px, inliers
        )
        if not residual <= max_residual_px:
            raise RectificationError(
                f"calibration row residual {residual:.3g} px exceeds max_residual_px={max_residual_px}"
            )
        return rect

    @classmethod
    def _from_fundamental(
        cls,
        F: np.ndarray,
        pl_in: np.ndarray,
        pr_in: np.ndarray,
        image_size: tuple[int, int],
        disparity_px: float,
        min_parallax_px: float,
        inliers: np.ndarray,
    ) -> tuple[StereoRectifier, float]:
        """The rectifier of ``F`` and its inlier correspondences (N, 2), with the inliers' max
        row residual [px]; refuses coplanar inliers and homographies that tear the image."""
        width, height = image_size
        parallax = _homography_parallax(pl_in, pr_in)
        if parallax < min_parallax_px:
            raise RectificationError(
                f"one homography explains all correspondences to {parallax:.3g} px "
                f"(< min_parallax_px={min_parallax_px}): points (nearly) coplanar, F undetermined"
            )
        H_right = _right_homography(F, image_size)
        H_left = _left_homography(F, H_right, pl_in, pr_in, image_size, disparity_px)
        corners = np.array([[0, 0, 1], [width, 0, 1], [0, height, 1], [width, height, 1]], float)
        for name, H in (("H_left", H_left), ("H_right", H_right)):
            if not np.isfinite(H).all():
                raise RectificationError(f"{name} is not finite: rectification failed")
            if (corners @ H[2] <= 0.0).any():
                raise RectificationError(f"{name} sends part of the image to infinity: rectification failed")
        rows_l, rows_r = _apply_h(H_left, pl_in)[:, 1], _apply_h(H_right, pr_in)[:, 1]
        residual = float(np.abs(rows_l - rows_r).max())
        return cls(F, H_left, H_right, image_size, residual, inliers), residual

    @classmethod
    def from_views(
        cls,
        views,
        image_size: tuple[int, int] = (640, 480),
        method: str = "lmeds",
        *,
        max_distance_px: float = 3.0,
        min_parallax_px: float = 0.1,
        ransac_threshold_px: float = 1.0,
        disparity_px: float | None = None,
        affine_fallback: bool = True,
    ) -> StereoRectifier:
        """Pooled, robust calibration from several views of the same rigid rig (paper Sec. 2.3).

        A rigid rig has one fundamental matrix at every pose: the marks seen at each pose of
        the arm (the exploration poses, say) are correspondences of one ``F``, so they are
        pooled (the same mark at two poses is two correspondences). ``F`` is then fitted
        robustly over the pool (LMedS over 8-point samples, its inlier threshold 2.5 robust
        standard deviations of the Sampson distance, so it adapts to the pixel noise; then
        8-point least-squares refits on the inliers: :func:`fundamental_8point`), and the
        homographies are built from it as in :meth:`from_correspondences`.

        Why: the pair is nearly parallel, so its epipoles lie far outside the image
        (~``f / tan(toe)``, about 9700 px for 1.9 deg of toe-in); with one view of 8-20 marks
        at 1-2 px noise the epipole's estimate is ill-conditioned and often lands inside the
        image (the homographies would tear it). Tens of views bring hundreds of
        correspondences and average the noise down; the acceptance test is the median
        Sampson distance (noise alone gives ``0.67 sigma``), not the maximum row residual,
        which grows with the pool's size under noise.

        Args:
            views: ``[(pts_left, pts_right), ...]``, each (N_i, 2) pixels of the same stationary
                marks at one pose; N_i may differ (a mark out of view), sum >= 8.
            image_size: ``(width, height)`` [px].
            method: as :meth:`from_correspondences`; ``"lmeds"`` (default) needs no threshold.
            max_distance_px: largest accepted median Sampson distance of the inliers [px].
            min_parallax_px, ransac_threshold_px, disparity_px: as :meth:`from_correspondences`.
            affine_fallback: if the projective ``F`` is refused (its epipole inside the image,
                or its median distance above ``max_distance_px``), rectify with the affine
                ``F`` of the same inliers (:func:`fundamental_affine`, epipoles at infinity:
                it cannot tear the image; its rows carry the perspective the affine model
                leaves out, ~3 px on the default scene's 1.9 deg vergence).

        Returns:
            The rectifier; ``inliers`` (sum N_i,) marks the pooled correspondences kept, in
            the order of ``views``; ``calibration_residual_px`` is their max row residual.

        Raises:
            RectificationError: no views, a malformed view, fewer than 8 correspondences in
                all, degenerate points, failed rectification, or a median distance above
                ``max_distance_px``.
        """
        views = list(views)
        if not views:
            raise RectificationError("from_views needs at least one view of (pts_left, pts_right)")
        pls, prs = [], []
        for i, view in enumerate(views):
            if len(view) != 2:
                raise RectificationError(f"view {i} must be a pair (pts_left, pts_right)")
            a, b = _as_points(f"view {i} pts_left", view[0]), _as_points(f"view {i} pts_right", view[1])
            if a.shape != b.shape:
                raise RectificationError(f"view {i}: pts_left {a.shape} and pts_right {b.shape} differ in shape")
            pls.append(a)
            prs.append(b)
        pl, pr = np.vstack(pls), np.vstack(prs)
        if len(pl) < 8:
            raise RectificationError(f"rectification needs >= 8 correspondences in all views, got {len(pl)}")
        if method not in METHODS:
            raise RectificationError(f"unknown method {method!r}; expected one of {METHODS}")
        image_size = _image_size(image_size)
        disparity_px = _disparity(disparity_px, image_size)
        F, inliers = _estimate_fundamental(pl, pr, method, ransac_threshold_px)
        pl_in, pr_in = pl[inliers], pr[inliers]

        def accepted(F: np.ndarray) -> StereoRectifier:
            median = float(np.median(sampson_distance(F, pl_in, pr_in)))
            if not median <= max_distance_px:
                raise RectificationError(
                    f"median distance {median:.3g} px of the calibration marks to their epipolar lines "
                    f"exceeds max_distance_px={max_distance_px}"
                )
            return cls._from_fundamental(F, pl_in, pr_in, image_size, disparity_px, min_parallax_px, inliers)[0]

        try:
            return accepted(F)
        except RectificationError as projective:
            if not affine_fallback:
                raise
            try:
                return accepted(fundamental_affine(pl_in, pr_in))
            except RectificationError as affine:
                raise RectificationError(f"{projective}; the affine fallback too: {affine}") from None
