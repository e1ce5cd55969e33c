"""The scene's objects: planar square markers and the background plane (world side).

A :class:`Marker` is a landmark, a calibration mark or the target: a textured square with
its centre, normal, size and texture (``kind``, ``index``); :class:`BackgroundPlane` is the
large cluttered wall behind them. Both are plain geometry, validated once and read-only,
so a renderer may cache what it derives from them (their textures are in
:mod:`~avs_viz.world.textures`, their images in :mod:`~avs_viz.world.render`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError

MARKER_KINDS = ("landmark", "calibration", "target")

# Fill colour of each kind (BGR): landmarks blue-ish, calibration marks yellow-green, target red.
KIND_COLORS: dict[str, tuple[int, int, int]] = {
    "landmark": (205, 125, 35),
    "calibration": (40, 205, 175),
    "target": (45, 40, 215),
}


def _unit(v: np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=float).reshape(3)
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n < 1e-12:
        raise ConfigError(f"{name} must be a finite non-zero 3-vector, got {v}")
    return v / n


def _plane_axes(normal: np.ndarray, up: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """In-plane axes ``(right, down)`` of a plane facing a viewer along ``-normal``.

    ``right = up x normal`` makes ``(right, down, -normal)`` a right-handed frame with OpenCV
    axes, so a camera looking straight at the plane sees texture x to the right, y down.
    """
    if up is None:
        up = np.array([0.0, 0.0, 1.0]) if abs(normal[2]) < 0.9 else np.array([0.0, -1.0, 0.0])
    up = np.asarray(up, dtype=float).reshape(3)
    up = up - (up @ normal) * normal
    n_up = float(np.linalg.norm(up))
    if n_up < 1e-9:
        raise ConfigError("the up direction must not be parallel to the normal")
    up = up / n_up
    return np.cross(up, normal), -up


@dataclass(frozen=True, eq=False)
class Marker:
    """A planar square marker in the world.

    Attributes:
        center: centre (3,) [m], world frame.
        normal: unit normal (3,), pointing towards the viewer (the textured side).
        size: side length [m].
        kind: ``"landmark" | "calibration" | "target"`` (picks the colour scheme).
        index: picks a distinct texture within the kind.
        up: in-plane direction of the texture's top edge (3,); ``None`` takes world +z
            (world -y when the normal is close to z). Only the texture's rotation depends on it.
        corners: derived, (4, 3) [m], order top-left, top-right, bottom-right, bottom-left
            as seen from the front.
    """

    center: np.ndarray
    normal: np.ndarray
    size: float
    kind: str = "landmark"
    index: int = 0
    up: np.ndarray | None = None
    right_axis: np.ndarray = field(init=False, repr=False)
    down_axis: np.ndarray = field(init=False, repr=False)
    corners: np.ndarray = field(init=False, repr=False)
    _frame: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        c = np.array(self.center, dtype=float).reshape(3)  # a copy: the caller's stays writable
        if not np.all(np.isfinite(c)):
            raise ConfigError(f"marker centre must be finite, got {c}")
        n = _unit(self.normal, "marker normal")
        if not (np.isfinite(self.size) and self.size > 0):
            raise ConfigError(f"marker size must be > 0 [m], got {self.size}")
        if self.kind not in MARKER_KINDS:
            raise ConfigError(f"marker kind must be one of {MARKER_KINDS}, got {self.kind!r}")
        if int(self.index) != self.index or self.index < 0:
            raise ConfigError(f"marker index must be a non-negative integer, got {self.index}")
        r, d = _plane_axes(n, self.up)
        h = 0.5 * float(self.size)
        offsets = h * np.array([-r - d, r - d, r + d, -r + d])  # (4, 3) corners around the centre
        self._set_centre(c, offsets, np.stack([r, d, n, c]))  # frame (4, 3), stacked once for the renderer
        for name, value in (("normal", n), ("right_axis", r), ("down_axis", d)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "index", int(self.index))
        object.__setattr__(self, "size", float(self.size))

    def _set_centre(self, c: np.ndarray, offsets: np.ndarray, frame: np.ndarray) -> None:
        frame[3] = c
        for name, value in (("center", c), ("corners", c + offsets), ("_frame", frame), ("_offsets", offsets)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    def moved_to(self, center) -> Marker:
        """The same marker (orientation, size, texture) with its centre at ``center`` (3,) [m];
        cheaper than a new one (the moving target gets one every tick)."""
        c = np.array(center, dtype=float).reshape(3)
        if not np.all(np.isfinite(c)):
            raise ConfigError(f"marker centre must be finite, got {c}")
        m = object.__new__(Marker)
        m.__dict__.update(self.__dict__)
        m._set_centre(c, self._offsets, self._frame.copy())
        return m


@dataclass(frozen=True, eq=False)
class BackgroundPlane:
    """The large cluttered plane behind the scene.

    Attributes:
        point: centre of the textured rectangle (3,) [m], world frame.
        normal: unit normal (3,) towards the viewer.
        up: in-plane up direction of the texture (3,) (made orthogonal to the normal).
        width, height: extent of the textured rectangle [m].
        right_axis, down_axis: derived in-plane unit axes (3,) of the texture's x and y.
    """

    point: np.ndarray
    normal: np.ndarray
    up: np.ndarray
    width: float
    height: float
    right_axis: np.ndarray = field(init=False, repr=False)
    down_axis: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        p = np.array(self.point, dtype=float).reshape(3)
        n = _unit(self.normal, "background normal")
        if not (np.isfinite(self.width) and np.isfinite(self.height) and self.width > 0 and self.height > 0):
            raise ConfigError(f"background size must be > 0 [m], got {self.width} x {self.height}")
        r, d = _plane_axes(n, self.up)
        for name, value in (("point", p), ("normal", n), ("up", -d), ("right_axis", r), ("down_axis", d)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "width", float(self.width))
        object.__setattr__(self, "height", float(self.height))
