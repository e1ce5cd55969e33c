"""Stationary-point transition models (eqs. 14-25) and the VSTIF split (eqs. 26-27).

A stationary point seen at ``(x, y, d)`` (rectified left column, row, disparity) at step k
is predicted at step k+1 from landmarks seen at both steps. Three models (METHOD.md Sec. 3):

``paper``
    :math:`t = (x, y, 1) / d` (eq. 14-15, :math:`\\bar{s} = 1/d`), :math:`t' = M t` with
    :math:`M = [t_l(k+1)] [t_l(k)]^+` (eq. 23-24), 9 unknowns, >= 3 landmarks. Drops the
    camera translation: exact only for pure rotation or for points on the landmark plane.
``affine``
    :math:`t' = A t + c`, 12 unknowns, >= 4 non-coplanar landmarks. Exact for a calibrated
    parallel rig, where ``t = K p / (f b)`` is linear in the 3-D point ``p``.
``projective``
    :math:`\\tilde{q}' \\sim H \\tilde{q}`, :math:`\\tilde{q} = (x, y, d, 1)`, 4x4 homography
    (15 dof) by normalised DLT, >= 5 landmarks, no 4 coplanar. Exact for any (uncalibrated)
    rectification: the rectified frame is a projective image of space, so a rigid motion
    acts as :math:`G T G^{-1}` (METHOD.md Sec. 2).

All fits are linear least squares when more than the minimum number of landmarks is given.
They run every 33 ms tick, so they use a few dozen small numpy operations (one LAPACK
call: a thin SVD of at most (L, 4), or a 16x16 eigh) and no OpenCV.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .errors import TransitionFitError
from .small import eigh_small

if TYPE_CHECKING:
    from .stereo import StereoRectifier

MODELS = ("paper", "affine", "projective")
MIN_LANDMARKS = {"paper": 3, "affine": 4, "projective": 5}

# Relative singular value of a (column-scaled) design matrix below which the landmarks are
# treated as degenerate.
_RANK_TOL = 1e-10
# Below this ratio of the two smallest to the largest eigenvalue of the DLT's normal matrix,
# the projective fit falls back to an SVD of the design (eigh would lose > ~1e-10 relative).
_EIGH_GAP_MIN = 1e-6

def _as_xyd(name: str, a) -> np.ndarray:
    """Validate an (N, 3) array of rectified ``(x, y, d)``, returned as float64."""
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3:
        raise TransitionFitError(f"{name} must have shape (N, 3) of rectified (x, y, d), got {a.shape}")
    if not np.isfinite(a).all():
        raise TransitionFitError(f"{name} contains non-finite values (NaN or inf)")
    return a


def _t_coords(name: str, q: np.ndarray) -> np.ndarray:
    """:math:`t = (x, y, 1) / d` (eq. 14-15), (N, 3)."""
    d = q[:, 2]
    if not d.all():
        raise TransitionFitError(f"{name} has a zero disparity: t = (x, y, 1)/d is undefined")
    inv_d = 1.0 / d
    t = q * inv_d[:, None]
    t[:, 2] = inv_d
    return t


def _from_t(t: np.ndarray) -> np.ndarray:
    """Inverse of :func:`_t_coords`: ``(x, y, d) = (t0/t2, t1/t2, 1/t2)`` (eq. 24), (N, 3)."""
    w = t[:, 2]
    if not w.all():
        raise TransitionFitError("a predicted point has t_2 = 0 (infinite disparity)")
    inv = 1.0 / w
    q = t * inv[:, None]
    q[:, 2] = inv
    return q


def _lstsq(D: np.ndarray, Y: np.ndarray, what: str) -> np.ndarray:
    """``argmin_B |D B - Y|`` (D (N, p), Y (N, 3)) by a thin SVD of the column-scaled ``D``.

    An SVD and not the normal equations: a minimal set of landmarks (3 for ``paper``, 4 for
    ``affine``) can be ill-conditioned, and squaring its condition number cost up to 2e-4 px
    on noise-free data in 200 random trials (the SVD: < 1e-9 px). Column scaling changes the
    conditioning, not the solution.
    """
    ms = (D * D).sum(axis=0) * (1.0 / len(D))  # (p,)
    if not ms.all():
        raise TransitionFitError(f"degenerate landmarks for the {what} model (a coordinate is 0)")
    s = 1.0 / np.sqrt(ms)
    U, S, Vt = np.linalg.svd(D * s, full_matrices=False)
    if not S[-1] > _RANK_TOL * S[0]:
        raise TransitionFitError(f"degenerate landmarks for the {what} model (rank-deficient fit)")
    return (Vt.T * (s[:, None] / S)) @ (U.T @ Y)  # (p, 3)


def _fit_paper(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """``M`` (3, 3) with :math:`t(k+1) \\approx M t(k)` (eq. 23).

    Least squares row by row, :math:`M = T_1^T (T_0^T)^+ = [t_l(k+1)][t_l(k)]^+` (``T`` stacks
    the landmarks' ``t`` as rows; the exact inverse for three landmarks).
    """
    return _lstsq(_t_coords("ref_k", q0), _t_coords("ref_k1", q1), "paper").T


def _fit_affine(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """``[A | c]`` (3, 4) with :math:`t(k+1) \\approx A t(k) + c`, fitted on centred ``t``."""
    t0 = _t_coords("ref_k", q0)
    t1 = _t_coords("ref_k1", q1)
    mu = t0.sum(axis=0) * (1.0 / len(t0))
    D = np.ones((len(t0), 4))
    D[:, :3] = t0 - mu
    B = _lstsq(D, t1, "affine")  # (4, 3): t1 = (t0 - mu) B[:3] + B[3]
    Ac = np.empty((3, 4))
    Ac[:, :3] = B[:3].T
    Ac[:, 3] = B[3] - mu @ B[:3]
    return Ac


def _fit_projective(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """4x4 homography ``H`` with :math:`\\tilde{q}(k+1) \\sim H \\tilde{q}(k)` (normalised DLT).

    Both point sets are normalised with the landmarks' centroid and RMS spread at k, the
    same scale on all three axes (Hartley): :math:`a = N \\tilde{q}(k)`,
    :math:`b = N \\tilde{q}(k+1)`. Not per axis: ``d`` spreads ~20 times less than ``x`` and
    ``y``, and stretching it to unit spread weights its pixel noise ~20 times more in the
    algebraic error; with 12 landmarks at 0.5 px noise that made the mean prediction error
    4.6 px against 0.6 px with isotropic scaling (measured, 200 random rig motions).

    Each landmark gives three equations :math:`h_j \\cdot a - b_j \\, (h_4 \\cdot a) = 0`,
    ``j = 1..3`` (:math:`h_j` the rows of ``H``), i.e. :math:`\\mathcal{A} h = 0` with
    ``h`` (16,). ``h`` is the eigenvector of the smallest eigenvalue of the 16x16
    :math:`\\mathcal{A}^T \\mathcal{A}`, which has the block form

    .. math::

        \\mathcal{A}^T \\mathcal{A} =
        \\begin{bmatrix} I_3 \\otimes G & -[A_1\\, A_2\\, A_3]^T \\\\
        -[A_1\\, A_2\\, A_3] & A^T \\mathrm{diag}(|b|^2) A \\end{bmatrix}, \\quad
        G = A^T A, \\; A_j = A^T \\mathrm{diag}(b_j) A

    (``A`` stacks the ``a``), computed as one product of the (3L, 16) design with itself
    (fewer numpy calls than assembling the blocks). One 16x16 ``eigh`` is cheaper than
    the SVD of the design and as exact (~1e-11 px on noise-free landmarks) unless the
    spectral gap is small (the minimal 5 landmarks): then the SVD is used. Finally
    :math:`H = N^{-1} H_n N`, scaled so that the centroid keeps homogeneous weight 1.
    """
    n = len(q0)
    mu = q0.sum(axis=0) * (1.0 / n)
    c0 = q0 - mu
    ms = (c0 * c0).sum() * (1.0 / (3 * n))  # mean square per axis
    if not ms > 0.0:
        raise TransitionFitError("all landmarks coincide: degenerate for the projective model")
    s = 1.0 / math.sqrt(ms)
    a = np.ones((n, 4))
    np.multiply(c0, s, out=a[:, :3])
    b = q1 - mu
    b *= s  # (n, 3)
    # The design (3n, 16), rows h_j . a - b_j (h_4 . a): one product gives A^T A (the
    # block form above, to rounding) in 8 numpy calls instead of ~16 block assignments.
    D = np.zeros((n, 3, 16))
    D[:, 0, 0:4] = a
    D[:, 1, 4:8] = a
    D[:, 2, 8:12] = a
    np.multiply(b[:, :, None], a[:, None, :], out=D[:, :, 12:])
    np.negative(D[:, :, 12:], out=D[:, :, 12:])
    D = D.reshape(3 * n, 16)
    AtA = D.T @ D
    lam, V = eigh_small(AtA)
    if lam[1] > _EIGH_GAP_MIN * lam[15]:
        h = V[:, 0]
    else:
        # Small spectral gap (few landmarks, e.g. the minimal 5): the eigenvector of the
        # squared system would lose ~eps * lam15 / lam1; take the SVD of the design itself.
        _, S, Vt = np.linalg.svd(D, full_matrices=True)
        if not S[14] > _RANK_TOL * S[0]:
            raise TransitionFitError(
                "degenerate landmarks for the projective model (4 of them coplanar, or fewer "
                "than 5 in general position)"
            )
        h = Vt[15]
    H = h.reshape(4, 4)
    # Fix the scale: homogeneous coordinate 1 at the centroid (never 0 for a motion that
    # keeps the landmarks finite and in front of the rig).
    w = H[3, 3]
    if not abs(w) > 1e-9:
        raise TransitionFitError("projective fit sends the landmarks' centroid to infinity")
    # Denormalise: N = diag(s, s, s, 1) [[I, -mu], [0, 1]], H <- N^-1 H_n N.
    H = H * (1.0 / w)
    H[:3, 3] *= 1.0 / s
    H[3, :3] *= s
    H[:, 3] -= H[:, :3] @ mu
    H[:3] += mu[:, None] * H[3]
    return H


_FITTERS = {"paper": _fit_paper, "affine": _fit_affine, "projective": _fit_projective}


def _apply(model: str, matrix: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Map points at k, (M, 3), to k+1 with a fitted matrix (eq. 24 for ``paper``)."""
    if model == "projective":
        h = q @ matrix[:, :3].T
        h += matrix[:, 3]  # (M, 4)
        w = h[:, 3:]
        if not w.all():
            raise TransitionFitError("a predicted point went to infinity (w = 0)")
        out = h[:, :3]
        out /= w
    elif model == "paper":
        out = _from_t(_t_coords("pts_k", q) @ matrix.T)
    else:
        out = _from_t(_t_coords("pts_k", q) @ matrix[:, :3].T + matrix[:, 3])
    return out


def _fit(ref_k, ref_k1, model: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    fitter = _FITTERS.get(model)
    if fitter is None:
        raise ValueError(f"unknown transition model {model!r}; expected one of {MODELS}")
    q0 = np.asarray(ref_k, dtype=float)
    q1 = np.asarray(ref_k1, dtype=float)
    if not (q0.ndim == 2 and q0.shape[1] == 3 and q1.shape == q0.shape and np.isfinite(q0).all() and np.isfinite(q1).all()):
        q0 = _as_xyd("ref_k", q0)  # raises the specific error
        q1 = _as_xyd("ref_k1", q1)
    if q0.shape != q1.shape:
        raise TransitionFitError(f"ref_k {q0.shape} and ref_k1 {q1.shape} differ in shape")
    if len(q0) < MIN_LANDMARKS[model]:
        raise TransitionFitError(
            f"the {model} model needs >= {MIN_LANDMARKS[model]} landmarks, got {len(q0)}"
        )
    return fitter(q0, q1), q0, q1


def fit_matrix(model: str, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """The transition matrix of ``model`` fitted to rectified landmarks ``q0`` -> ``q1``, (L, 3)
    float64 each, finite and at least :data:`MIN_LANDMARKS` of them: the per-tick form of
    :func:`fit_transition` for callers that validate their own input. Raises
    ``TransitionFitError`` on degenerate landmarks."""
    return _FITTERS[model](q0, q1)


def apply_matrix(model: str, matrix: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Points at k, (M, 3) float64, mapped to k+1 by a fitted ``matrix`` (unchecked form of
    :meth:`Transition.apply`)."""
    return _apply(model, matrix, q)


@dataclass(frozen=True, eq=False)
class Transition:
    """A fitted stationary-point transition from step k to step k+1.

    Attributes:
        model: one of :data:`MODELS`.
        matrix: ``M`` (3, 3) for ``paper``, ``[A | c]`` (3, 4) for ``affine``, ``H`` (4, 4)
            for ``projective``.
        residual_px: RMS over the landmarks of the norm of the fit error in rectified
            ``(x, y, d)`` [rectified px]; ~0 when the model explains the landmarks.
    """

    model: str
    matrix: np.ndarray
    residual_px: float

    def apply(self, pts_k) -> np.ndarray:
        """Rectified ``(x, y, d)`` at k+1, (M, 3), of stationary points at k, (M, 3)."""
        return _apply(self.model, self.matrix, _as_xyd("pts_k", pts_k))


def fit_transition(ref_k, ref_k1, model: str = "projective") -> Transition:
    """Fit a transition model to landmarks seen at steps k and k+1 (eq. 23 and variants).

    Args:
        ref_k, ref_k1: rectified ``(x, y, d)`` of the same stationary landmarks, (L, 3) each.
        model: ``"paper"``, ``"affine"`` or ``"projective"``.

    Raises:
        ValueError: unknown model.
        TransitionFitError: fewer landmarks than :data:`MIN_LANDMARKS`, shape mismatch,
            non-finite values, zero disparities (``paper``, ``affine``), degenerate landmarks.
    """
    matrix, q0, q1 = _fit(ref_k, ref_k1, model)
    matrix.setflags(write=False)
    err = _apply(model, matrix, q0)
    err -= q1
    err *= err
    residual = math.sqrt(err.sum(axis=1).mean())
    return Transition(model, matrix, residual)


def predict_stationary(ref_k, ref_k1, pts_k, model: str = "projective") -> np.ndarray:
    """Where points seen at k would be at k+1 had they not moved (the VSTIF, eq. 24).

    Args:
        ref_k: rectified ``(x, y, d)`` of stationary landmarks at k, (L, 3).
        ref_k1: the same landmarks at k+1, (L, 3).
        pts_k: rectified ``(x, y, d)`` of the points to predict at k, (M, 3).
        model: ``"paper"``, ``"affine"`` or ``"projective"``.

    Returns:
        Predicted rectified ``(x, y, d)`` at k+1, (M, 3).

    Raises:
        ValueError: as :func:`fit_transition`, and for a bad ``pts_k``.
    """
    matrix, _, _ = _fit(ref_k, ref_k1, model)
    return _apply(model, matrix, _as_xyd("pts_k", pts_k))


@dataclass(frozen=True, eq=False)
class VSTIFSplit:
    """The observed image motion of the target split into self- and target motion.

    Attributes:
        x_prime: VSTIF :math:`x'_o(k+1) = [x_1, y_1, x_2, y_2]`, (4,) [px, original images].
        dx_self: :math:`x'_o(k+1) - x_o(k)` (eq. 26), (4,) [px per step].
        dx_target: :math:`x_o(k+1) - x'_o(k+1)` (eq. 27), (4,) [px per step].
        fit_residual_px: the transition's fit residual on the landmarks [rectified px].
        dx_self_epipolar: :math:`x'_o(k+1) - \\bar x_o(k)` where :math:`\\bar x_o(k)` is
            :math:`x_o(k)` moved onto its epipolar constraint (both rows averaged). The
            VSTIF carries that averaged row, so this difference is free of the tracker's
            row noise that ``dx_self`` keeps: the estimator's input of choice.
    """

    x_prime: np.ndarray
    dx_self: np.ndarray
    dx_target: np.ndarray
    fit_residual_px: float
    dx_self_epipolar: np.ndarray | None = None


def _as_feature(name: str, x) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.shape != (4,):
        raise ValueError(f"{name} must be [x_left, y_left, x_right, y_right], shape (4,), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains non-finite values (NaN or inf)")
    return a


def split_motion(
    rectifier: StereoRectifier,
    lm_left_k,
    lm_right_k,
    lm_left_k1,
    lm_right_k1,
    x_o_k,
    x_o_k1,
    model: str = "projective",
) -> VSTIFSplit:
    """Split the target's image motion from k to k+1 (eqs. 24-27).

    Rectifies the landmarks and the target, predicts the target at k+1 as if stationary
    (:func:`predict_stationary`), maps the prediction back to both original images (eq. 25:
    the right point is ``(x' - d', y')`` before :math:`H_r^{-1}`), and differences.

    Args:
        rectifier: the stereo rectifier of the rig.
        lm_left_k, lm_right_k: landmark pixels at k in the left and right image, (L, 2) each.
        lm_left_k1, lm_right_k1: the same landmarks at k+1, (L, 2) each.
        x_o_k, x_o_k1: target feature ``[x_l, y_l, x_r, y_r]`` at k and k+1, (4,) [px].
        model: transition model, see :data:`MODELS`.

    Returns:
        :class:`VSTIFSplit`; ``dx_self + dx_target == x_o_k1 - x_o_k``.
    """
    xo_k = _as_feature("x_o_k", x_o_k)
    xo_k1 = _as_feature("x_o_k1", x_o_k1)
    ref_k = rectifier.rectify(lm_left_k, lm_right_k)
    ref_k1 = rectifier.rectify(lm_left_k1, lm_right_k1)
    transition = fit_transition(ref_k, ref_k1, model)
    return split_with(rectifier, transition, xo_k, xo_k1, transition.residual_px)


def split_with(rectifier: StereoRectifier, transition: "Transition", x_o_k, x_o_k1, fit_residual_px: float) -> VSTIFSplit:
    """The VSTIF split (eqs. 24-27) of a target feature under an already fitted transition.

    Rectifies ``x_o_k``, maps it with ``transition`` and back to both original images, and
    differences with ``x_o_k`` and ``x_o_k1`` ([x_l, y_l, x_r, y_r] [px] each).
    """
    xo_k = np.asarray(x_o_k, dtype=float)
    xo_k1 = np.asarray(x_o_k1, dtype=float)
    o_k = rectifier.rectify(xo_k[None, :2], xo_k[None, 2:])
    return split_rectified(rectifier, transition.apply(o_k), o_k, xo_k, xo_k1, fit_residual_px)


def split_rectified(rectifier: StereoRectifier, o_k1_pred: np.ndarray, o_k: np.ndarray, x_o_k: np.ndarray,
                    x_o_k1: np.ndarray, fit_residual_px: float) -> VSTIFSplit:
    """The VSTIF split from the rectified target at k, ``o_k`` (1, 3), and its stationary
    prediction at k+1, ``o_k1_pred`` (1, 3): both back to the original images (eq. 25),
    differenced with ``x_o_k`` and ``x_o_k1`` ((4,) float64 each, unchecked)."""
    px = rectifier.pixels(np.concatenate((o_k1_pred, o_k)))
    x_prime = px[0]
    return VSTIFSplit(x_prime, x_prime - x_o_k, x_o_k1 - x_prime, fit_residual_px, x_prime - px[1])
