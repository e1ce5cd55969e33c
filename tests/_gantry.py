"""A world in plain numpy (tests and ``docs/design.md``): a 3-axis gantry carrying a stereo
pair, written against :class:`avs_viz.interface.World` alone, with no truth to give.

It stands for your own arm and cameras: the run loop and the controller take it as they
take the simulated world, and nothing in ``avs_viz.world`` is used.
"""

import numpy as np

from avs_viz.interface import JointLimits, Observation, StepCheck


class GantryWorld:
    """Joints: the rig's x, y, z [m]; two cameras look along +z, 0.12 m apart, f = 500 px; the
    target swings along x (``speed`` [m/s] at its centre) once tracking starts; 12 marks
    stand still around it. Commands take effect a tick after their image."""

    dt = 1.0 / 30.0
    n_joints = 3
    image_size = (640, 480)
    truth = None  # a real arm tells no truth: the run reports no error metrics

    def __init__(self, seed: int = 0, speed: float = 0.1):
        rng = np.random.default_rng(seed)
        self.q = np.zeros(3)
        self.t = self.t_track = 0.0
        self.last_step = StepCheck()
        self.speed = speed
        self.target0 = np.array([0.0, 0.0, 1.5])
        ang = np.linspace(0, 2 * np.pi, 12, endpoint=False)
        self.marks = np.column_stack([0.5 * np.cos(ang), 0.35 * np.sin(ang), rng.uniform(1.2, 1.6, 12)])
        self._queue = []  # (t_effective, u)
        self._u = np.zeros(3)
        self._moving = False

    def joint_limits(self) -> JointLimits:
        return JointLimits(np.full(3, -0.5), np.full(3, 0.5), np.full(3, 0.5))

    def target(self) -> np.ndarray:
        """Where the target is (this world's own state, not given to the run)."""
        return self.target0 + [0.1 * np.sin(self.speed / 0.1 * self.t_track), 0.0, 0.0]

    def project(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels of points ``p`` (..., 3) [m] in the left and right images."""
        out = []
        # left, right camera centre relative to the rig; principal points shifted by half the
        # disparity at 1.5 m, so that the image centres see the same point 1.5 m ahead
        for dx, cx in ((-0.06, 300.0), (0.06, 340.0)):
            c = p - (self.q + [dx, 0.0, 0.0])
            out.append(500.0 * c[..., :2] / c[..., 2:] + [cx, 240.0])
        return out[0], out[1]

    def sense(self) -> Observation:
        tl, tr = self.project(self.target())
        ll, lr = self.project(self.marks)
        ok = np.ones(len(self.marks), dtype=bool)
        return Observation(
            t=self.t,
            theta=self.q.copy(),
            target_left=tl,
            target_right=tr,
            target_ok=True,
            landmarks_left=ll,
            landmarks_right=lr,
            landmarks_ok=ok,
        )

    def calibration_marks(self):
        return self.project(self.marks)

    def command(self, u, t_image) -> None:
        self._queue.append((t_image + self.dt, np.asarray(u, dtype=float)))

    def step(self) -> None:
        while self._queue and self._queue[0][0] <= self.t + 1e-9:
            self._u = self._queue.pop(0)[1]
        v = self.joint_limits().velocity
        speed = float(np.max(np.abs(self._u) / v))
        u = np.clip(self._u, -v, v) if np.isfinite(self._u).all() else np.zeros(3)
        q = self.q + u * self.dt
        excess = float(max(0.0, np.max(np.abs(q) - 0.5)))
        self.q = np.clip(q, -0.5, 0.5)
        self.last_step = StepCheck(True, speed, excess)
        self.t += self.dt
        if self._moving:
            self.t_track += self.dt

    def start_target(self) -> None:
        self._moving = True

    def apply(self, config) -> None:
        pass

    def images(self):
        return None

    def close(self) -> None:
        pass
