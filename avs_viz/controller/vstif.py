"""Stationary-point transition models (eqs. 14-25) and the VSTIF split (eqs. 26-27).

A stationary point seen at ``(x, y, d)`` (rectified left column, row, disparity) at step k
is predicted at step k+1 from landmarks seen at both steps. Three models (METHOD.md Sec. 3),
one class each (:class:`PaperModel`, :class:`AffineModel`, :class:`ProjectiveModel`):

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

Adding a model: subclass :class:`TransitionModel`, give it a ``name`` and the ``shape`` of
its matrix, write ``fit`` (a classmethod: landmarks at k and k+1 -> a fitted model) and
``apply`` (points at k -> points at k+1), decorate it with :func:`register`, and add the
name and its minimum number of landmarks to ``config.MODELS`` / ``config.MIN_LANDMARKS``
(the one table of models, which the configuration validates against). The controller, the
CLI and the demo then offer it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from ..errors import TransitionFitError
from .checks import all_finite
from .config import MIN_LANDMARKS, MODELS

if TYPE_CHECKING:
    from .stereo import StereoRectifier

__all__ = [
    "MIN_LANDMARKS",
    "MODELS",
    "TRANSITION_MODELS",
    "AffineModel",
    "PaperModel",
    "ProjectiveModel",
    "Transition",
    "TransitionModel",
    "VSTIFSplit",
    "fit_transition",
    "predict_stationary",
    "register",
    "split_motion",
    "split_rectified",
    "split_with",
]

#: Relative singular value of a (column-scaled) design matrix below which the landmarks
#: are treated as degenerate.
RANK_TOL = 1e-10
#: Below this ratio of the two smallest to the largest eigenvalue of the DLT's normal
#: matrix, the projective fit takes the SVD of the design instead (the eigenvector of the
#: squared system would lose more than ~1e-10 relative).
EIGH_GAP_MIN = 1e-6


# --------------------------------------------------------------------------- the models
class TransitionModel:
    """A fitted stationary-point transition from step k to step k+1.

    Subclasses set ``name`` (a key of ``config.MODELS``) and ``shape`` and write
    :meth:`fit` and :meth:`apply`; :func:`register` adds them to :data:`TRANSITION_MODELS`
    and sets ``min_landmarks`` from ``config.MIN_LANDMARKS``. Both methods take finite
    ``(x, y, d)`` rows (the callers validate) and raise :class:`TransitionFitError` on
    landmarks or points the model cannot handle.

    Args:
        matrix: the model's matrix, ``shape``; copied unless ``copy=False`` (then, if it is a
            float64 array, it is taken and made read-only).

    Attributes:
        matrix: the model's matrix, ``shape``, read-only.
    """

    name: ClassVar[str]
    shape: ClassVar[tuple[int, int]]
    min_landmarks: ClassVar[int]

    def __init__(self, matrix: np.ndarray, copy: bool = True):
        m = np.array(matrix, dtype=float, copy=copy or None)
        if m.shape != self.shape or not np.isfinite(m).all():
            raise TransitionFitError(f"a {self.name} transition needs a finite {self.shape} matrix, got {m.shape}")
        m.setflags(write=False)
        self.matrix = m

    @classmethod
    def fit(cls, q_k: np.ndarray, q_k1: np.ndarray) -> TransitionModel:
        """The model fitted to landmarks ``q_k -> q_k1``, (L, 3) each, L >= ``min_landmarks``."""
        raise NotImplementedError

    def apply(self, p: np.ndarray) -> np.ndarray:
        """Points seen at k, (M, 3), where they are at k+1 had they not moved, (M, 3)."""
        raise NotImplementedError


#: The transition models by name (the names of ``config.MODELS``).
TRANSITION_MODELS: dict[str, type[TransitionModel]] = {}


def register(cls: type[TransitionModel]) -> type[TransitionModel]:
    """Class decorator: make ``cls`` the model of its ``name`` (which ``config.MODELS`` lists)."""
    if cls.name not in MODELS:
        raise ValueError(f"transition model {cls.name!r} is not in config.MODELS {MODELS}")
    cls.min_landmarks = MIN_LANDMARKS[cls.name]
    TRANSITION_MODELS[cls.name] = cls
    return cls


def model_class(name: str) -> type[TransitionModel]:
    """The model registered as ``name``; ValueError for an unknown one."""
    cls = TRANSITION_MODELS.get(name)
    if cls is None:
        raise ValueError(f"unknown transition model {name!r}; expected one of {tuple(TRANSITION_MODELS)}")
    return cls


def t_coords(q: np.ndarray, name: str = "pts_k") -> np.ndarray:
    """:math:`t = (x, y, 1) / d` (eqs. 14-15) of rectified ``(x, y, d)``, (N, 3) -> (N, 3).

    The map ``(a, b, c) -> (a / c, b / c, 1 / c)`` is its own inverse, so the same function
    takes ``t`` back to ``(x, y, d) = (t_0 / t_2, t_1 / t_2, 1 / t_2)`` (eq. 24).
    """
    d = q[:, 2]
    if not d.all():
        raise TransitionFitError(f"{name} has a zero disparity: t = (x, y, 1)/d is undefined")
    inv_d = 1.0 / d  # (N,)
    t = q * inv_d[:, None]
    t[:, 2] = inv_d
    return t


def _from_t(t: np.ndarray) -> np.ndarray:
    """``(x, y, d)`` of ``t`` (eq. 24); a point with ``t_2 = 0`` has an infinite disparity."""
    if not t[:, 2].all():
        raise TransitionFitError("a predicted point has t_2 = 0 (infinite disparity)")
    return t_coords(t)


def _lstsq(D: np.ndarray, Y: np.ndarray, model: str) -> np.ndarray:
    """``argmin_B |D B - Y|``, D (N, p), Y (N, 3) -> B (p, 3), by ``np.linalg.lstsq`` (an SVD).

    An SVD and not the normal equations: a minimal set of landmarks (3 for ``paper``, 4 for
    ``affine``) can be ill-conditioned, and squaring its condition number cost up to 2e-4 px
    on noise-free data in 200 random trials (the SVD: < 1e-9 px). The columns are scaled to
    unit mean square first, so that the rank test (singular values below ``RANK_TOL`` times
    the largest) judges the landmarks' geometry, not the units of ``t``; the solution is the
    same.
    """
    ms = (D * D).sum(axis=0) / len(D)  # (p,) mean squares
    if not ms.all():
        raise TransitionFitError(f"degenerate landmarks for the {model} model (a coordinate is 0)")
    if not np.isfinite(ms).all():
        raise TransitionFitError(f"the {model} model's design is not finite (a disparity too close to 0)")
    scale = 1.0 / np.sqrt(ms)
    B, _, rank, _ = np.linalg.lstsq(D * scale, Y, rcond=RANK_TOL)
    if rank < D.shape[1]:
        raise TransitionFitError(f"degenerate landmarks for the {model} model (rank-deficient fit)")
    return B * scale[:, None]


@register
class PaperModel(TransitionModel):
    """The paper's model: :math:`t(k+1) = M \\, t(k)` (eqs. 23-24), ``M`` (3, 3).

    Least squares row by row, :math:`M = T_1^T (T_0^T)^+ = [t_l(k+1)][t_l(k)]^+` (``T``
    stacks the landmarks' ``t`` as rows; the exact inverse for three landmarks).
    """

    name = "paper"
    shape = (3, 3)

    @classmethod
    def fit(cls, q_k, q_k1):
        t0, t1 = t_coords(q_k, "ref_k"), t_coords(q_k1, "ref_k1")  # (L, 3) each
        return cls(_lstsq(t0, t1, cls.name).T)

    def apply(self, p):
        return _from_t(t_coords(p) @ self.matrix.T)


@register
class AffineModel(TransitionModel):
    """:math:`t(k+1) = A \\, t(k) + c`, ``[A | c]`` (3, 4), fitted on ``t`` centred at the
    landmarks' mean (which keeps the design well conditioned)."""

    name = "affine"
    shape = (3, 4)

    @classmethod
    def fit(cls, q_k, q_k1):
        t0, t1 = t_coords(q_k, "ref_k"), t_coords(q_k1, "ref_k1")  # (L, 3) each
        mu = t0.sum(axis=0) / len(t0)  # (3,)
        D = np.empty((len(t0), 4))
        D[:, :3] = t0 - mu
        D[:, 3] = 1.0
        B = _lstsq(D, t1, cls.name)  # (4, 3): t1 = (t0 - mu) B[:3] + B[3]
        A = B[:3].T
        return cls(np.column_stack([A, B[3] - A @ mu]))

    def apply(self, p):
        return _from_t(t_coords(p) @ self.matrix[:, :3].T + self.matrix[:, 3])


_EYE3 = np.eye(3)[:, :, None]  # (3, 3, 1)


@register
class ProjectiveModel(TransitionModel):
    """4x4 homography ``H`` with :math:`\\tilde{q}(k+1) \\sim H \\tilde{q}(k)`, normalised DLT.

    Both point sets are normalised with the landmarks' centroid and RMS spread at k, the
    same scale on all three axes (Hartley): :math:`a = N \\tilde{q}(k)`,
    :math:`b = N \\tilde{q}(k+1)`. Not per axis: ``d`` spreads ~20 times less than ``x`` and
    ``y``, and stretching it to unit spread weights its pixel noise ~20 times more in the
    algebraic error; with 12 landmarks at 0.5 px noise that made the mean prediction error
    4.6 px against 0.6 px with isotropic scaling (measured, 200 random rig motions).

    Each landmark gives three equations :math:`h_j \\cdot a - b_j \\, (h_4 \\cdot a) = 0`,
    ``j = 1..3`` (:math:`h_j` the rows of ``H``), i.e. :math:`\\mathcal{A} h = 0` with
    ``h`` (16,) and the design :math:`\\mathcal{A}` (3L, 16). ``h`` is the eigenvector of
    the smallest eigenvalue of :math:`\\mathcal{A}^T \\mathcal{A}` (16, 16, ``np.linalg.eigh``), which is as
    exact as the SVD of the design (~1e-11 px on noise-free landmarks) and half its cost,
    unless the spectral gap is small (the minimal 5 landmarks): then the SVD is used.
    Finally :math:`H = N^{-1} H_n N`, scaled so that the centroid keeps homogeneous weight 1.
    """

    name = "projective"
    shape = (4, 4)

    @classmethod
    def fit(cls, q_k, q_k1):
        n = len(q_k)
        mu = q_k.sum(axis=0) / n  # (3,) centroid at k
        c0 = q_k - mu
        ms = np.vdot(c0, c0) / (3 * n)  # mean square per axis
        if not ms > 0.0:
            raise TransitionFitError("all landmarks coincide: degenerate for the projective model")
        s = 1.0 / math.sqrt(ms)
        a = np.empty((n, 4))  # (L, 4) normalised (x, y, d, 1) at k
        a[:, :3] = c0 * s
        a[:, 3] = 1.0
        minus_b = (mu - q_k1) * s  # (L, 3) normalised (x, y, d) at k+1, negated
        # equation j of landmark i: [e_j (x) a_i, -b_ij a_i] . h = 0, the design (3L, 16)
        D = np.concatenate(
            [(_EYE3 * a[:, None, None, :]).reshape(n, 3, 12), minus_b[:, :, None] * a[:, None, :]], axis=2
        )
        D = D.reshape(3 * n, 16)
        lam, V = np.linalg.eigh(D.T @ D)  # ascending
        if lam[1] > EIGH_GAP_MIN * lam[15]:
            h = V[:, 0]
        else:
            _, S, Vt = np.linalg.svd(D)
            if not S[14] > RANK_TOL * S[0]:
                raise TransitionFitError(
                    "degenerate landmarks for the projective model (4 of them coplanar, or "
                    "fewer than 5 in general position)"
                )
            h = Vt[15]
        H = h.reshape(4, 4)
        # the scale: homogeneous weight 1 at the centroid (never 0 for a motion that keeps
        # the landmarks finite and in front of the rig)
        w = H[3, 3]
        if not abs(w) > 1e-9:
            raise TransitionFitError("projective fit sends the landmarks' centroid to infinity")
        H = H * (1.0 / w)
        # denormalise: N = diag(s, s, s, 1) [[I, -mu], [0, 1]], H <- N^-1 H_n N
        H[:3, 3] *= 1.0 / s
        H[3, :3] *= s
        H[:, 3] -= H[:, :3] @ mu
        H[:3] += mu[:, None] * H[3]
        return cls(H, copy=False)  # H is the fit's own

    def apply(self, p):
        H = self.matrix
        h = p @ H[:, :3].T + H[:, 3]  # (M, 4) homogeneous
        w = h[:, 3:]
        if not w.all():
            raise TransitionFitError("a predicted point went to infinity (w = 0)")
        return h[:, :3] / w


# --------------------------------------------------------------------------- checked public forms
def _as_xyd(name: str, a) -> np.ndarray:
    """Validate an (N, 3) array of rectified ``(x, y, d)``, returned as float64."""
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3:
        raise TransitionFitError(f"{name} must have shape (N, 3) of rectified (x, y, d), got {a.shape}")
    if not all_finite(a):
        raise TransitionFitError(f"{name} contains non-finite values (NaN or inf)")
    return a


def _fit(ref_k, ref_k1, model: str) -> tuple[TransitionModel, np.ndarray, np.ndarray]:
    cls = model_class(model)
    q0 = _as_xyd("ref_k", ref_k)
    q1 = _as_xyd("ref_k1", ref_k1)
    if q0.shape != q1.shape:
        raise TransitionFitError(f"ref_k {q0.shape} and ref_k1 {q1.shape} differ in shape")
    if len(q0) < cls.min_landmarks:
        raise TransitionFitError(f"the {model} model needs >= {cls.min_landmarks} landmarks, got {len(q0)}")
    return cls.fit(q0, q1), q0, q1


@dataclass(frozen=True, eq=False)
class Transition:
    """A fitted transition and how well it explains its landmarks.

    Attributes:
        model: one of :data:`MODELS`.
        matrix: ``M`` (3, 3) for ``paper``, ``[A | c]`` (3, 4) for ``affine``, ``H`` (4, 4)
            for ``projective`` (read-only).
        residual_px: RMS over the landmarks of the norm of the fit error in rectified
            ``(x, y, d)`` [rectified px]; ~0 when the model explains the landmarks.
    """

    model: str
    matrix: np.ndarray
    residual_px: float

    def __post_init__(self) -> None:
        fitted = model_class(self.model)(self.matrix)  # validates the matrix
        object.__setattr__(self, "matrix", fitted.matrix)
        object.__setattr__(self, "_fitted", fitted)

    def apply(self, pts_k) -> np.ndarray:
        """Rectified ``(x, y, d)`` at k+1, (M, 3), of stationary points at k, (M, 3)."""
        return self._fitted.apply(_as_xyd("pts_k", pts_k))


def fit_transition(ref_k, ref_k1, model: str = "projective") -> Transition:
    """Fit a transition model to landmarks seen at steps k and k+1 (eq. 23 and variants).

    Args:
        ref_k, ref_k1: rectified ``(x, y, d)`` of the same stationary landmarks, (L, 3) each.
        model: a name of :data:`MODELS`.

    Raises:
        ValueError: unknown model.
        TransitionFitError: fewer landmarks than :data:`MIN_LANDMARKS`, shape mismatch,
            non-finite values, zero disparities (``paper``, ``affine``), degenerate landmarks.
    """
    fitted, q0, q1 = _fit(ref_k, ref_k1, model)
    err = fitted.apply(q0) - q1  # (L, 3)
    residual = math.sqrt(np.vdot(err, err) / len(err))
    return Transition(model, fitted.matrix, residual)


def predict_stationary(ref_k, ref_k1, pts_k, model: str = "projective") -> np.ndarray:
    """Where points seen at k would be at k+1 had they not moved (the VSTIF, eq. 24).

    Args:
        ref_k: rectified ``(x, y, d)`` of stationary landmarks at k, (L, 3).
        ref_k1: the same landmarks at k+1, (L, 3).
        pts_k: rectified ``(x, y, d)`` of the points to predict at k, (M, 3).
        model: a name of :data:`MODELS`.

    Returns:
        Predicted rectified ``(x, y, d)`` at k+1, (M, 3).

    Raises:
        ValueError: as :func:`fit_transition`, and for a bad ``pts_k``.
    """
    fitted, _, _ = _fit(ref_k, ref_k1, model)
    return fitted.apply(_as_xyd("pts_k", pts_k))


# --------------------------------------------------------------------------- the split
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
    if not all_finite(a):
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


def split_with(rectifier: StereoRectifier, transition: Transition, x_o_k, x_o_k1, fit_residual_px: float) -> VSTIFSplit:
    """The VSTIF split (eqs. 24-27) of a target feature under an already fitted transition.

    Rectifies ``x_o_k``, maps it with ``transition`` and back to both original images, and
    differences with ``x_o_k`` and ``x_o_k1`` ([x_l, y_l, x_r, y_r] [px] each).
    """
    xo_k = np.asarray(x_o_k, dtype=float)
    xo_k1 = np.asarray(x_o_k1, dtype=float)
    o_k = rectifier.rectify(xo_k[None, :2], xo_k[None, 2:])
    return split_rectified(rectifier, transition.apply(o_k)[0], o_k[0], xo_k, xo_k1, fit_residual_px)


def split_rectified(
    rectifier: StereoRectifier,
    o_k1_pred: np.ndarray,
    o_k: np.ndarray,
    x_o_k: np.ndarray,
    x_o_k1: np.ndarray,
    fit_residual_px: float,
) -> VSTIFSplit:
    """The VSTIF split (eqs. 25-27) from the rectified target at k, ``o_k`` (3,), and its
    stationary prediction at k+1, ``o_k1_pred`` (3,).

    Both go back to the original images (eq. 25), ``x'_o(k+1)`` and
    :math:`\\bar x_o(k)`, and are differenced with ``x_o_k`` and ``x_o_k1`` ((4,) each).
    """
    x_prime, x_o_k_epipolar = rectifier.pixels(np.array([o_k1_pred, o_k]))  # (4,) each
    return VSTIFSplit(x_prime, x_prime - x_o_k, x_o_k1 - x_prime, fit_residual_px, x_prime - x_o_k_epipolar)
