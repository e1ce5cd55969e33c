"""Template tracker with sub-pixel refinement (controller side: it sees images only).

The paper's features (three or more landmarks and the target, prespecified by the operator)
were tracked every 33 ms by a template-matching module. Here one :class:`TemplateTracker`
per camera image keeps one fixed grey template per feature, cut at the operator's sub-pixel
position, and in each new image

1. cuts a search window of ``template_size + 2 search_radius`` pixels around the predicted
   position (clipped to the image),
2. scores it with ``cv2.matchTemplate(..., TM_CCOEFF_NORMED)`` (zero-mean normalised
   cross-correlation, invariant to gain and offset),
3. refines the integer peak to sub-pixel precision on the 3x3 score neighbourhood.

Sub-pixel refinement: a parabola through three samples of a peak that is not a parabola is
biased towards the integer pixel ("pixel locking"). NCC peaks of smooth images are close to
Gaussian, so the default ``"gaussian"`` estimator fits a parabola to the logarithm of the
scores (exact for a Gaussian peak), separably per axis; ``"parabola"`` (per axis) and
``"quadratic"`` (a 2-D quadratic least-squares fit over the 3x3, which also captures an
inclined peak) are available for comparison.

This module must not import the simulated world (``camera``, ``render``).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, replace

import cv2
import numpy as np

from .errors import ConfigError
from .settings import check_fields, setting

SUBPIXEL_METHODS = ("gaussian", "parabola", "quadratic")
_MIN_TEMPLATE_STD = 1.0  # [grey levels]


def _check_template_size(template_size) -> None:
    if not _is_int(template_size) or template_size < 5 or template_size % 2 == 0:
        raise ConfigError(f"template_size must be an odd integer >= 5 [px], got {template_size!r}")


def _check_radius(radius, name: str) -> None:
    if not _is_int(radius) or radius < 1:
        raise ConfigError(f"{name} must be an integer >= 1 [px], got {radius!r}")


def _check_score(score, name: str) -> None:
    if not (_is_number(score) and -1.0 < score <= 1.0):
        raise ConfigError(f"{name} must be a number in (-1, 1], got {score!r}")


def _check_subpixel(subpixel) -> None:
    if subpixel not in SUBPIXEL_METHODS:
        raise ConfigError(f"subpixel must be one of {SUBPIXEL_METHODS}, got {subpixel!r}")


def _is_number(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def _is_int(x) -> bool:
    return _is_number(x) and math.isfinite(x) and int(x) == x


@dataclass(frozen=True)
class TrackerConfig:
    """The policy of :class:`StereoFeatureTracker`: one place for its defaults, checked at once.

    Every tick each feature is searched near its prediction; a feature lost there gets a
    wider search around where it should be; one lost for ``full_search_after`` ticks is
    searched in the whole image (one such feature per tick, in turn). The wider searches
    see more of the image, so they ask for a closer match.

    Each field is a setting of the schema, ``tracker.<field>`` (its meaning, unit and range:
    its :func:`~avs_viz.settings.setting`). ``near_radius`` 21: OpenCV's ``matchTemplate``
    costs ~2.5x more per feature from radius 22 on. The calibration frame is the start pose
    again (only the noise moves the marks), so its search is small.
    """

    template_size: int = setting(21, help="side of the square templates (odd)", unit="px", low=5, high=201)
    subpixel: str = setting("gaussian", help="the sub-pixel peak estimator", choices=SUBPIXEL_METHODS)
    near_radius: int = setting(21, help="half-width of the search around each prediction", unit="px", low=1)
    near_min_score: float = setting(
        0.6, help="NCC peak below which the near search reports a feature lost", low=-1.0, low_open=True, high=1.0
    )
    wide_radius: int = setting(
        90, help="half-width of a lost feature's wider search (>= near_radius)", unit="px", low=1
    )
    wide_min_score: float = setting(0.85, help="NCC peak the wider search asks for", low=-1.0, low_open=True, high=1.0)
    full_search_after: int = setting(
        5,
        help="ticks a feature is lost before whole-image searches for it start (0: at once; a large number: never)",
        unit="ticks",
        low=0,
    )
    full_min_score: float = setting(
        0.85, help="NCC peak the whole-image search asks for", low=-1.0, low_open=True, high=1.0
    )
    calibration_radius: int = setting(
        20, help="half-width of the search in the frame that calibrates the stereo rig", unit="px", low=1
    )

    def __post_init__(self) -> None:
        check_fields(self)
        _check_template_size(self.template_size)
        if self.wide_radius < self.near_radius:
            raise ConfigError(f"wide_radius ({self.wide_radius}) must be >= near_radius ({self.near_radius}) [px]")

    def with_(self, **changes) -> TrackerConfig:
        """A copy with ``changes`` applied (checked again)."""
        unknown = set(changes) - set(self.__dataclass_fields__)
        if unknown:
            raise ConfigError(f"unknown tracker setting(s): {', '.join(sorted(unknown))}")
        return replace(self, **changes)

    def near_tracker(self, search_radius: int | None = None) -> TemplateTracker:
        """A fresh :class:`TemplateTracker` searching as the near search does (within
        ``search_radius`` [px] instead of ``near_radius`` if given)."""
        radius = self.near_radius if search_radius is None else search_radius
        return TemplateTracker(self.template_size, radius, self.near_min_score, self.subpixel)


@dataclass
class TrackResult:
    """One image's tracking result for N features.

    Attributes:
        uv: positions (N, 2) [px]; the last good position where ``ok`` is False.
        score: NCC peak (N,), in [-1, 1]; NaN where no search was possible.
        ok: (N,) True where the feature was found: ``score >= min_score``, the peak not on
            the border of the score map, and the search window inside the image enough to
            hold the template one pixel around the peak.
    """

    uv: np.ndarray
    score: np.ndarray
    ok: np.ndarray


def to_gray(bgr: np.ndarray) -> np.ndarray:
    """BGR (H, W, 3) uint8 -> grey (H, W) uint8; a grey image is returned as is."""
    if bgr.ndim == 2:
        return bgr
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)


def _offset_1d(sm: float, s0: float, sp: float, gaussian: bool) -> float:
    """Sub-pixel offset of the maximum through three samples at -1, 0, +1 (largest at 0).

    Parabola: ``dx = (s_- - s_+) / (2 (s_- - 2 s_0 + s_+))``; Gaussian: the same on
    ``log s`` (used when the three scores are positive). Clipped to [-0.5, 0.5].
    """
    if gaussian and sm > 0.0 and s0 > 0.0 and sp > 0.0:
        sm, s0, sp = math.log(sm), math.log(s0), math.log(sp)
    den = sm - 2.0 * s0 + sp
    if not den < 0.0:  # flat, not a maximum, or NaN: no refinement
        return 0.0
    return min(max(0.5 * (sm - sp) / den, -0.5), 0.5)


def _offset_quadratic(n: list[list[float]]) -> tuple[float, float]:
    """Maximum of the least-squares quadratic ``a + b x + c y + d x^2 + e x y + f y^2`` over
    a 3x3 neighbourhood ``n[y + 1][x + 1]``; clipped to [-1, 1] (the cross term can put
    the maximum of an inclined peak beyond half a pixel)."""
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = n
    col0, col1, col2 = a0 + b0 + c0, a1 + b1 + c1, a2 + b2 + c2
    row0, row1, row2 = a0 + a1 + a2, b0 + b1 + b2, c0 + c1 + c2
    b = (col2 - col0) / 6.0
    c = (row2 - row0) / 6.0
    d = (col0 + col2 - 2.0 * col1) / 6.0
    f = (row0 + row2 - 2.0 * row1) / 6.0
    e = (a0 + c2 - a2 - c0) / 4.0
    det = 4.0 * d * f - e * e
    if not (d < 0.0 and det > 0.0):  # not a maximum
        return 0.0, 0.0
    dx = (e * c - 2.0 * f * b) / det
    dy = (e * b - 2.0 * d * c) / det
    return min(max(dx, -1.0), 1.0), min(max(dy, -1.0), 1.0)


class TemplateTracker:
    """Fixed-template NCC tracker of N image features in one camera.

    Args:
        template_size: side of the square template [px], odd, >= 5.
        search_radius: half-width of the search range around the prediction [px], >= 1;
            motions between frames larger than this (minus one pixel) are lost.
        min_score: NCC peak below which a feature is reported lost, in (-1, 1].
        subpixel: ``"gaussian"`` (default), ``"parabola"`` or ``"quadratic"``, see the
            module docstring.
        update_below: ``None`` (default) keeps the operator's templates for ever, as the
            paper's tracker did; fixed templates fail once the view has rotated or scaled
            by more than a few per cent. A score in ``[update_below, 1]`` is left alone; a
            found feature scoring in ``[min_score, update_below)`` gets a new template cut
            at its new sub-pixel position. Updates follow appearance changes at the cost
            of a random-walk drift of about the per-frame error per update.
    """

    def __init__(
        self,
        template_size: int = TrackerConfig.template_size,
        search_radius: int = 20,
        min_score: float = TrackerConfig.near_min_score,
        subpixel: str = TrackerConfig.subpixel,
        update_below: float | None = None,
    ):
        _check_template_size(template_size)
        _check_radius(search_radius, "search_radius")
        _check_score(min_score, "min_score")
        _check_subpixel(subpixel)
        if update_below is not None and not (min_score < update_below <= 1.0):
            raise ConfigError(f"update_below must be in (min_score, 1] or None, got {update_below}")
        self.template_size = int(template_size)
        self.search_radius = int(search_radius)
        self.min_score = float(min_score)
        self.subpixel = subpixel
        self.update_below = None if update_below is None else float(update_below)
        self.n_updates = 0  # templates replaced so far (all features)
        self._templates: list[np.ndarray] = []
        self._textured: list[bool] = []
        self._uv = np.zeros((0, 2))

    to_gray = staticmethod(to_gray)

    @property
    def n_features(self) -> int:
        return len(self._templates)

    @property
    def uv(self) -> np.ndarray:
        """Last good positions (N, 2) [px] (a copy)."""
        return self._uv.copy()

    @property
    def templates(self) -> list[np.ndarray]:
        """The templates, (template_size, template_size) float32 each (copies)."""
        return [t.copy() for t in self._templates]

    def init(self, gray: np.ndarray, uv0: np.ndarray) -> None:
        """Cut one template per feature, centred exactly on ``uv0``.

        Args:
            gray: the first image, (H, W) uint8 or float (a BGR uint8 image is converted).
            uv0: (N, 2) [px] positions prespecified by the operator. Each template is
                sampled bilinearly (``cv2.getRectSubPix``) so that its centre pixel
                ``((s-1)/2, (s-1)/2)`` is ``uv0`` itself; parts outside the image repeat
                the border pixels. A template with a grey-level standard deviation below
                1 (a flat patch) makes its feature always lost.
        """
        gray = self._check_image(gray)
        uv0 = np.asarray(uv0, dtype=float).reshape(-1, 2)
        if not np.all(np.isfinite(uv0)):
            raise ConfigError("initial positions must be finite")
        s = self.template_size
        self._templates = [cv2.getRectSubPix(gray, (s, s), (float(u), float(v)), patchType=cv2.CV_32F) for u, v in uv0]
        # a (nearly) flat template has no defined NCC peak: such a feature is never ok
        self._textured = [float(t.std()) >= _MIN_TEMPLATE_STD for t in self._templates]
        self._uv = uv0.copy()

    def track(self, gray: np.ndarray, predicted_uv: np.ndarray | None = None) -> TrackResult:
        """Find every feature in a new image.

        Args:
            gray: (H, W) uint8 or float image (a BGR uint8 image is converted).
            predicted_uv: (N, 2) [px] centres of the search windows; default: the last
                good positions. Non-finite rows are reported lost.

        Returns:
            The :class:`TrackResult`; the tracker's last good positions are updated where
            ``ok``.
        """
        if not self._templates:
            raise ConfigError("call init() before track()")
        gray = self._check_image(gray)
        N = len(self._templates)
        pred = self._uv if predicted_uv is None else np.asarray(predicted_uv, dtype=float).reshape(-1, 2)
        if pred.shape[0] != N:
            raise ConfigError(f"predicted_uv has {pred.shape[0]} rows, the tracker has {N} features")
        Himg, Wimg = gray.shape
        h = self.template_size // 2
        s = self.template_size
        uv = self._uv.copy()
        score = np.full(N, np.nan)
        ok = np.zeros(N, dtype=bool)
        gaussian = self.subpixel == "gaussian"
        quadratic = self.subpixel == "quadratic"
        to_f32 = gray.dtype != np.float32
        for i, (pu, pv) in enumerate(pred.tolist()):
            box = self._window(i, pu, pv, Wimg, Himg)
            if box is None:
                continue
            x0, y0, x1, y1 = box
            win = gray[y0:y1, x0:x1]
            if to_f32:
                win = win.astype(np.float32)
            res = cv2.matchTemplate(win, self._templates[i], cv2.TM_CCOEFF_NORMED)
            _, peak, _, (mx, my) = cv2.minMaxLoc(res)
            if not math.isfinite(peak):
                continue
            score[i] = peak
            rh, rw = res.shape
            if mx == 0 or my == 0 or mx == rw - 1 or my == rh - 1:
                continue  # the maximum may lie outside the window
            n = res[my - 1 : my + 2, mx - 1 : mx + 2].tolist()
            if quadratic:
                dx, dy = _offset_quadratic(n)
            else:
                dx = _offset_1d(n[1][0], n[1][1], n[1][2], gaussian)
                dy = _offset_1d(n[0][1], n[1][1], n[2][1], gaussian)
            if peak >= self.min_score:
                ok[i] = True
                uv[i] = (x0 + mx + h + dx, y0 + my + h + dy)
                if self.update_below is not None and peak < self.update_below:
                    centre = (float(uv[i, 0]), float(uv[i, 1]))
                    self._templates[i] = cv2.getRectSubPix(gray, (s, s), centre, patchType=cv2.CV_32F)
                    self._textured[i] = float(self._templates[i].std()) >= _MIN_TEMPLATE_STD
                    self.n_updates += 1
        self._uv = uv
        return TrackResult(uv=uv.copy(), score=score, ok=ok)

    def _window(self, i: int, pu: float, pv: float, width: int, height: int) -> tuple[int, int, int, int] | None:
        """The search window ``(x0, y0, x1, y1)`` [px] of feature ``i`` predicted at
        ``(pu, pv)`` in a ``width x height`` image; ``None``: no search."""
        if not (abs(pu) < 1e7 and abs(pv) < 1e7) or not self._textured[i]:  # also rejects NaN
            return None
        h, r, s = self.template_size // 2, self.search_radius, self.template_size
        cu, cv = int(round(pu)), int(round(pv))
        x0, y0 = max(cu - h - r, 0), max(cv - h - r, 0)
        x1, y1 = min(cu + h + r + 1, width), min(cv + h + r + 1, height)
        # the window must hold the template at the peak and its 8 neighbours
        if x1 - x0 < s + 2 or y1 - y0 < s + 2:
            return None
        return x0, y0, x1, y1

    def windows(
        self, image_size: tuple[int, int], predicted_uv: np.ndarray | None = None
    ) -> list[tuple[int, int, int, int]]:
        """The image rectangles ``(x0, y0, x1, y1)`` [px] that :meth:`track` reads for these
        predictions (default: the last good positions) in an image of ``image_size``
        ``(width, height)``: a renderer need draw no more than these."""
        pred = self._uv if predicted_uv is None else np.asarray(predicted_uv, dtype=float).reshape(-1, 2)
        W, H = image_size
        boxes = (self._window(i, pu, pv, W, H) for i, (pu, pv) in enumerate(pred.tolist()))
        return [b for b in boxes if b is not None]

    @staticmethod
    def _check_image(gray: np.ndarray) -> np.ndarray:
        gray = np.asarray(gray)
        if gray.ndim == 3 and gray.shape[2] == 3:
            gray = to_gray(gray)
        if gray.dtype == np.float64:
            gray = gray.astype(np.float32)
        if gray.ndim != 2 or gray.dtype not in (np.uint8, np.float32):
            raise ConfigError(f"expected a (H, W) uint8 or float image, got {gray.shape} {gray.dtype}")
        return gray


class StereoFeatureTracker:
    """Template trackers of one camera: a near search, a wide one and a whole-image one.

    Prediction for the next image: landmarks move with the median image motion of the
    landmarks found (they are all stationary, so one camera motion moves them together);
    the target with its own last motion. A lost feature is carried along with that median
    motion and searched in a wider window. Once features have been gone for
    ``config.full_search_after`` ticks, one of them per tick (in turn) is searched in the
    whole image; a landmark found that way shows where the camera has gone, so the other
    lost landmarks' searches move by the same offset.

    Args:
        gray: the first image (H, W), where the templates are cut.
        uv0: (N, 2) [px] the features' positions in it, the target first.
        config: the search radii, scores and delays (:class:`TrackerConfig`; default: its defaults).
    """

    def __init__(self, gray: np.ndarray, uv0: np.ndarray, config: TrackerConfig | None = None):
        c = TrackerConfig() if config is None else config
        if not isinstance(c, TrackerConfig):
            raise ConfigError(f"config must be a TrackerConfig, got {type(c).__name__}")
        self.config = c
        common = dict(template_size=c.template_size, subpixel=c.subpixel)
        self.near = c.near_tracker()
        self.wide = TemplateTracker(search_radius=c.wide_radius, min_score=c.wide_min_score, **common)
        self.full = TemplateTracker(search_radius=max(gray.shape), min_score=c.full_min_score, **common)
        for t in (self.near, self.wide, self.full):
            t.init(gray, uv0)
        self.lost_ticks = np.zeros(len(uv0), dtype=int)
        self.uv = np.asarray(uv0, dtype=float).copy()  # (N, 2) last estimate
        self.ok = np.ones(len(uv0), dtype=bool)
        self.pred = self.uv.copy()
        self.score = np.ones(len(uv0))
        self._turn = 0

    def windows(self, image_size: tuple[int, int]) -> list[tuple[int, int, int, int]]:
        """The rectangles the next :meth:`track` reads while every feature is found."""
        return self.near.windows(image_size, self.pred)

    def track(self, gray: np.ndarray, full_image=None):
        """Track in ``gray``; when a feature is lost, the wider searches run in
        ``full_image()`` if given (``gray`` may then hold only the :meth:`windows`)."""
        res = self.near.track(gray, self.pred)
        uv, ok, score = res.uv.copy(), res.ok.copy(), res.score.copy()
        lost = ~ok
        if lost.any():
            if full_image is not None:
                gray = full_image()
            pred = np.where(lost[:, None], self.pred, np.nan)
            wide = self.wide.track(gray, pred)
            take = lost & wide.ok
            uv[take], ok[take], score[take] = wide.uv[take], True, wide.score[take]
            long_lost = np.flatnonzero(~ok & (self.lost_ticks >= self.config.full_search_after))
            if long_lost.size:
                i = int(long_lost[self._turn % long_lost.size])
                self._turn += 1
                h, w = gray.shape
                query = np.full((len(uv), 2), np.nan)
                query[i] = (w / 2.0, h / 2.0)
                full = self.full.track(gray, query)
                if full.ok[i]:
                    uv[i], ok[i], score[i] = full.uv[i], True, full.score[i]
                    if i > 0:  # a landmark: the others lost moved with it
                        offset = full.uv[i] - self.pred[i]
                        others = ~ok
                        others[0] = False
                        self.pred[others] += offset
        self.lost_ticks = np.where(ok, 0, self.lost_ticks + 1)
        uv = np.where(ok[:, None], uv, self.pred)
        both = ok & self.ok
        both[0] = False  # the target moves on its own
        motion = np.median(uv[both] - self.uv[both], axis=0) if both.any() else np.zeros(2)
        nxt = uv + motion
        if ok[0] and self.ok[0]:
            nxt[0] = uv[0] + (uv[0] - self.uv[0])
        self.pred, self.uv, self.ok, self.score = nxt, uv, ok, score
        return uv, ok
