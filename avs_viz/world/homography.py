"""Where the background and the markers land in a camera image (world side): the
plane-induced homographies, mip levels and boxes the renderer warps with, for all cameras
of a tick in vectorised numpy passes."""

from __future__ import annotations

import numpy as np


def texture_to_plane(size_m_x, size_m_y, n_px_x, n_px_y) -> np.ndarray:
    """Affine map texture pixel (x, y, 1) -> plane coordinates (a, b, 1) [m] of a texture of
    ``n_px_x x n_px_y`` px centred on a ``size_m_x x size_m_y`` rectangle:
    ``a = (x + 1/2) s_x - size_m_x / 2`` with ``s_x = size_m_x / n_px_x`` [m per px], and so
    for ``b``. Arrays broadcast: (..., 3, 3)."""
    sx, sy = np.divide(size_m_x, n_px_x), np.divide(size_m_y, n_px_y)
    A = np.zeros(np.broadcast(sx, sy).shape + (3, 3))
    A[..., 0, 0], A[..., 0, 2] = sx, 0.5 * (sx - size_m_x)
    A[..., 1, 1], A[..., 1, 2] = sy, 0.5 * (sy - size_m_y)
    A[..., 2, 2] = 1.0
    return A


def background_geometry(
    R_cw: np.ndarray,
    t_cw: np.ndarray,
    frame: np.ndarray,
    corners: np.ndarray,
    DK: np.ndarray,
    A: np.ndarray,
    rhs: np.ndarray,
    L: np.ndarray,
    near: float,
) -> tuple[np.ndarray, ...]:
    r"""The background plane as k cameras (``R_cw`` (k, 3, 3), ``t_cw`` (k, 3)) see it.

    ``frame`` (4, 3) holds the plane's texture axes ``r`` (right) and ``d`` (down), a point
    ``p`` [m] of it and its unit normal ``n`` (world frame); ``corners`` (4, 3) [m] bound the
    textured rectangle. Texture px of level 0 map to image px through the plane-induced
    homography

    .. math::

        H_0 = D K \, [R r, \; R d, \; R p + t] \, A, \qquad H_L = H_0 L_\ell

    (``A``: texture px to plane metres, :func:`texture_to_plane`; ``D``: the 1/k image of
    ``background_downscale``, ``DK = D K``; ``L`` (levels, 3, 3): level px to level-0 px,
    ``x_0 = (x_l + 1/2) s - 1/2`` per axis for INTER_AREA levels). The mip level ``l`` comes
    from the local scale at the plane point seen on the optical axis, ``x = H_0^{-1} rhs``
    with ``rhs = D (c_x, c_y, 1)``: scaled to ``x_2 = 1`` it maps to ``w = 1 / x_2``, so
    ``|det J| = |det H_0| / w^3 = |det H_0| |x_2|^3`` [image px^2 per texture px^2], and by
    Cramer's rule ``x_2 = det[h_0, h_1, rhs] / det H_0``. The floor of
    ``log2(1 / sqrt|det J|)`` leaves a minification in [1, 2), which bilinear sampling
    handles; a view along the plane (``x_2 = 0``: the axis never meets it) takes level 0.

    Returns:
        ``seen`` (k,): the camera on the plane's front side (``n_c . p_c < 0``); ``level``
        (k,); ``HL`` (k, 3, 3); ``behind`` (k,): a corner of the rectangle nearer than
        ``near`` [m] to the camera plane (or behind it); ``p_c``, ``n_c`` (k, 3): the
        plane's point [m] and normal in each camera frame.
    """
    X = frame @ R_cw.transpose(0, 2, 1)  # (k, 4, 3) rows: R r, R d, R p, R n
    X[:, 2] += t_cw  # R p + t
    p_c, n_c = X[:, 2], X[:, 3]  # (k, 3) [m], (k, 3)
    seen = (n_c * p_c).sum(axis=1) < -1e-9
    H0 = DK @ X[:, :3].transpose(0, 2, 1) @ A  # (k, 3, 3): D K [R r, R d, R p + t] A
    H0_rhs = H0.copy()
    H0_rhs[:, :, 2] = rhs  # h_0, h_1, rhs
    det = np.linalg.det(H0)  # (k,); 0 only for a camera in the plane (not seen)
    with np.errstate(divide="ignore", invalid="ignore"):
        area = np.abs(det) * np.abs(np.linalg.det(H0_rhs) / det) ** 3  # (k,) |det J|
    usable = seen & np.isfinite(area) & (area > 0)
    minification = 1.0 / np.sqrt(np.where(usable, area, 1.0))
    level = np.where(usable, np.minimum(np.floor(np.log2(np.maximum(minification, 1.0))), len(L) - 1), 0).astype(int)
    HL = H0 @ L[level]  # (k, 3, 3)
    behind = ((corners @ R_cw[:, 2].T + t_cw[:, 2]) <= near).any(axis=0)  # corners' depth (4, k) [m]
    return seen, level, HL, behind, p_c, n_c


def marker_geometry(
    R_cw: np.ndarray,
    t_cw: np.ndarray,
    points: np.ndarray,
    size: np.ndarray,
    K: np.ndarray,
    W: int,
    H: int,
    sizes: np.ndarray,
    near: float,
) -> tuple[np.ndarray, ...]:
    r"""Which of M markers k cameras (``R_cw`` (k, 3, 3), ``t_cw`` (k, 3)) draw, where and how.

    ``points`` (M, 8, 3): each marker's right, down and normal axes ``r, d, n``, its centre
    ``c`` and its four corners [m] (world frame), or (k, M, 8, 3): each camera's; ``size`` (M,) [m]; ``sizes`` the
    decreasing texture level sizes [px]. A marker is drawn where every corner is beyond
    ``near`` [m], it is seen from its front side (``n_c . c_c < 0``), and its ROI (the
    corners' pixel bounding box, a pixel more each side for the bilinear edge, clipped to
    the ``W x H`` image) is not empty. Its level is the smallest texture at least as large
    as its longest projected edge (a minification in [1, 2), which bilinear sampling
    handles), else the largest. Texture px ``(x, y, 1)`` map to marker-plane metres
    ``(a, b, 1)``, to the camera frame and to ROI px through

    .. math::

        H = K_{roi} \, [R r, \; R d, \; R c + t] \, A, \qquad
        A = \begin{bmatrix} s/S & 0 & s (1/S - 1)/2 \\ 0 & s/S & s (1/S - 1)/2 \\ 0 & 0 & 1 \end{bmatrix}

    (``s`` the marker's size, ``S`` the level's: :func:`texture_to_plane`; ``K_roi`` the
    intrinsics with the principal point moved by the ROI's origin).

    Returns:
        ``keep`` (k, M); ``box`` (k, M, 4) ROI ``(x0, y0, x1, y1)`` [px]; ``level`` (k, M);
        ``Hm`` (k, M, 3, 3); ``depth`` (k, M): the sum of the corners' z [m] (paint order).
    """
    k, M = len(R_cw), points.shape[-3]
    if points.ndim == 4:  # each camera's own (the scene at each camera's time)
        X = points.reshape(k, -1, 3) @ R_cw.transpose(0, 2, 1)
    else:
        X = points.reshape(-1, 3) @ R_cw.transpose(0, 2, 1)  # R v of every row, one product
    X = X.reshape(k, M, 8, 3)
    G_rows = X[:, :, (0, 1, 3)]  # (k, M, 3, 3) rows: R r, R d, R c
    G_rows[:, :, 2] += t_cw[:, None]  # R c + t
    centre_c = G_rows[:, :, 2]  # (k, M, 3) [m]
    corners_c = X[:, :, 4:] + t_cw[:, None, None]  # (k, M, 4, 3) [m]
    z = corners_c[..., 2]  # (k, M, 4) [m]
    visible = (z.min(axis=2) > near) & ((X[:, :, 2] * centre_c).sum(axis=2) < 0)  # (k, M): n_c . c_c < 0
    z_safe = np.where(visible[..., None], z, 1.0)  # no division by the depth of a skipped marker
    uv = corners_c[..., :2] / z_safe[..., None] * K[[0, 1], [0, 1]] + K[:2, 2]  # (k, M, 4, 2) [px]
    box = np.concatenate([np.floor(uv.min(axis=2)) - 1, np.ceil(uv.max(axis=2)) + 2], axis=2)  # (k, M, 4)
    box = np.minimum(np.maximum(box, 0), (W, H, W, H)).astype(int)  # clipped to the image
    keep = visible & (box[..., 2] > box[..., 0]) & (box[..., 3] > box[..., 1])
    d = uv[:, :, (1, 2, 3, 0)] - uv  # (k, M, 4, 2) edges [px]
    edge = np.sqrt((d * d).sum(axis=3).max(axis=2))  # (k, M) the longest [px]
    level = np.maximum(np.searchsorted(-sizes, -edge, side="right") - 1, 0)  # (k, M)
    G = G_rows.transpose(0, 1, 3, 2)  # (k, M, 3, 3): [R r, R d, R c + t]
    K_roi = np.empty(G.shape)
    K_roi[:] = K
    K_roi[..., :2, 2] -= box[..., :2]
    A = texture_to_plane(size, size, sizes[level], sizes[level])  # (k, M, 3, 3)
    return keep, box, level, K_roi @ G @ A, z.sum(axis=2)
