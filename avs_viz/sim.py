"""One simulated run: world, vision, controller, latency and metrics, tick by tick.

The loop per tick ``k`` (period ``T``):

1. vision measures the world (render + template tracking, or projection + noise);
2. the controller turns the :class:`~avs_viz.control.Observation` into a command;
3. the command joins a latency pipeline of ``N`` ticks; the one leaving it moves the arm;
4. the metrics compare against the truth (never fed back).

Before tracking starts the controller explores with small joint moves while the target
stands still (its initial Jacobian); the target's clock starts when tracking does, and the
metrics skip ``settle_s`` after that.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass

import numpy as np

from .config import RunConfig
from .errors import AVSError, ConfigError
from .control import AVSController, Observation, TrackedFeatures
from .small import median
from .world import World


# ---------------------------------------------------------------------------- vision
def _with_noise(uv: np.ndarray, noise_px: float, rng: np.random.Generator) -> np.ndarray:
    """A copy of ``uv`` with Gaussian pixel noise of ``noise_px`` [px] added."""
    if noise_px <= 0:
        return np.array(uv, dtype=float)
    return uv + rng.normal(0.0, noise_px, np.shape(uv))


class GeometricVision:
    """An ideal tracker: true projection plus Gaussian pixel noise; lost outside the image."""

    kind = "geometric"

    def __init__(self, world: World, noise_px: float, rng: np.random.Generator):
        self.world, self.noise_px, self.rng = world, float(noise_px), rng
        self.images: tuple[np.ndarray, np.ndarray] | None = None

    def _noisy(self, uv: np.ndarray) -> np.ndarray:
        return _with_noise(uv, self.noise_px, self.rng)

    def calibration_points(self) -> tuple[np.ndarray, np.ndarray]:
        """Marks seen by both cameras at the start pose: landmarks and calibration marks."""
        p = self.world.project()
        ok_l = np.concatenate([p.landmarks_visible, p.calibration_visible])
        left = np.vstack([p.landmarks_left, p.calibration_left])[ok_l]
        right = np.vstack([p.landmarks_right, p.calibration_right])[ok_l]
        return self._noisy(left), self._noisy(right)

    def measure(self) -> TrackedFeatures:
        p = self.world.project(calibration=False)
        t_hidden, lm_hidden = self.world.hidden_masks()
        t_ok = p.target_visible and not t_hidden
        lm_ok = p.landmarks_visible & ~lm_hidden
        # one draw for all (the same numbers, in the same order, as one draw per array)
        n_lm = len(lm_ok)
        uv = self._noisy(np.concatenate([p.target_left, p.target_right, p.landmarks_left.ravel(),
                                         p.landmarks_right.ravel()]))
        tl, tr = uv[0:2], uv[2:4]
        ll, lr = uv[4:4 + 2 * n_lm].reshape(n_lm, 2), uv[4 + 2 * n_lm:].reshape(n_lm, 2)
        if not t_ok:  # a tracker that does not see the target reports no position
            tl[:] = tr[:] = np.nan
        ll[~lm_ok] = np.nan
        lr[~lm_ok] = np.nan
        return TrackedFeatures(tl, tr, bool(t_ok), ll, lr, lm_ok)


class _StereoFeatureTracker:
    """Template trackers of one camera: a tight search, a wide one and a whole-image one.

    Prediction for the next image: landmarks move with the median image motion of the
    landmarks found (they are all stationary, so one camera motion moves them together);
    the target with its own last motion. A lost feature is carried along with that median
    motion and searched in a wider window. Once features have been gone for
    a while, one of them per tick (in turn) is searched in the whole image; a landmark
    found that way shows where the camera has gone, so the other lost landmarks' searches
    move by the same offset.
    """

    FULL_SEARCH_AFTER = 5  # ticks lost before whole-image searches start

    def __init__(self, gray: np.ndarray, uv0: np.ndarray, search_radius: int = 21, wide_radius: int = 90):
        from .tracker import TemplateTracker

        # 21 px: OpenCV's matchTemplate costs ~2.5x more per feature from radius 22 on
        self.near = TemplateTracker(search_radius=search_radius)
        # re-acquisition searches more of the image, so it asks for a closer match
        self.wide = TemplateTracker(search_radius=wide_radius, min_score=0.85)
        self.full = TemplateTracker(search_radius=max(gray.shape), min_score=0.85)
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
            long_lost = np.flatnonzero(~ok & (self.lost_ticks >= self.FULL_SEARCH_AFTER))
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
        motion = np.array([median(c) for c in (uv[both] - self.uv[both]).T.tolist()]) if both.any() else np.zeros(2)
        nxt = uv + motion
        if ok[0] and self.ok[0]:
            nxt[0] = uv[0] + (uv[0] - self.uv[0])
        self.pred, self.uv, self.ok, self.score = nxt, uv, ok, score
        return uv, ok


class RenderVision:
    """Rendered images and template tracking, as the paper's tracking module did.

    The trackers start at the operator's selection (the paper: "all reference markers and
    the target are prespecified by the programmer"): here the marks' positions in the
    first frame. From then on they see only images.
    """

    kind = "render"

    def __init__(self, world: World, noise_px: float, rng: np.random.Generator, seed: int, camera_thread: bool = True):
        from .render import SceneRenderer
        from .tracker import to_gray

        self.world, self.noise_px, self.rng = world, float(noise_px), rng
        #: render and track the right camera on a second thread (results are the same either way)
        self.camera_thread = bool(camera_thread)
        self._pool: ThreadPoolExecutor | None = None
        # grey images: what the tracker works on (the demo renders colour for display)
        self.renderer = SceneRenderer(world.camera, world.background_plane(), seed=seed,
                                      image_noise_gray=world.config.image_noise_gray, gray=True)
        self._landmark_markers = world.static_markers()
        self.images = self.render()
        gl, gr = (to_gray(im) for im in self.images)
        p = world.project()
        self.left = _StereoFeatureTracker(gl, np.vstack([p.target_left[None], p.landmarks_left]))
        self.right = _StereoFeatureTracker(gr, np.vstack([p.target_right[None], p.landmarks_right]))
        self._calib_sel = (p.calibration_left[p.calibration_visible], p.calibration_right[p.calibration_visible])

    def _scene(self) -> tuple[list, tuple[np.ndarray, np.ndarray]]:
        """The markers in view now and the two camera poses."""
        return self.world.scene_markers(self._landmark_markers), self.world.camera_poses()

    def render(self) -> tuple[np.ndarray, np.ndarray]:
        markers, (T_l, T_r) = self._scene()
        return (self.renderer.render(T_l, markers, self.rng), self.renderer.render(T_r, markers, self.rng))

    def calibration_points(self) -> tuple[np.ndarray, np.ndarray]:
        """Track landmarks and calibration marks in a fresh frame of the start pose (used once)."""
        from .tracker import TemplateTracker, to_gray

        cal_l, cal_r = self._calib_sel
        gl, gr = (to_gray(im) for im in self.images)
        tl, tr = TemplateTracker(), TemplateTracker()
        tl.init(gl, np.vstack([self.left.uv[1:], cal_l]))
        tr.init(gr, np.vstack([self.right.uv[1:], cal_r]))
        gl2, gr2 = (to_gray(im) for im in self.render())
        rl, rr = tl.track(gl2), tr.track(gr2)
        ok = rl.ok & rr.ok
        return self._noisy(rl.uv[ok]), self._noisy(rr.uv[ok])

    def _noisy(self, uv: np.ndarray) -> np.ndarray:
        return _with_noise(uv, self.noise_px, self.rng)

    def measure(self) -> TrackedFeatures:
        """Render and track both images, the right one on a second thread (``camera_thread``).

        While every feature is found, only the trackers' search windows are rendered (the
        whole image's pixels, see :meth:`SceneRenderer.draw`; ``images`` then holds them on a
        plain ground); a lost feature gets the whole image for its wider searches. OpenCV
        releases the GIL in its rendering and matching calls, so the two cameras run side by
        side. The random draws stay in their sequential order (left image noise, right image
        noise, then the pixel noise of both), so a run is the same with or without the thread.
        """
        markers, poses = self._scene()
        r = self.renderer
        view_l, view_r = r.views(poses, markers)  # shared state built here; the threads only read it
        noise = (r.draw_noise(self.rng), r.draw_noise(self.rng))

        size = (self.world.camera.width, self.world.camera.height)

        def side(view, offset, tracker):
            # only the near search windows are drawn, unless a feature is lost
            drawn = [r.draw(view, offset, tracker.windows(size))]

            def full_image():
                drawn.append(r.draw(view, offset))
                return drawn[-1]

            result = tracker.track(drawn[0], full_image)
            return drawn[-1], result

        if self.camera_thread:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="avs-right-camera")
            right = self._pool.submit(side, view_r, noise[1], self.right)
            img_l, (uv_l, ok_l) = side(view_l, noise[0], self.left)
            img_r, (uv_r, ok_r) = right.result()
        else:
            img_l, (uv_l, ok_l) = side(view_l, noise[0], self.left)
            img_r, (uv_r, ok_r) = side(view_r, noise[1], self.right)
        self.images = (img_l, img_r)
        uv_l, uv_r = self._noisy(uv_l), self._noisy(uv_r)
        return TrackedFeatures(uv_l[0].copy(), uv_r[0].copy(), bool(ok_l[0] and ok_r[0]),
                               uv_l[1:].copy(), uv_r[1:].copy(), (ok_l[1:] & ok_r[1:]).copy())

    def close(self) -> None:
        """Stop the second camera's thread (it also ends with the interpreter)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __getstate__(self):  # copies (the bench's) do not share the thread
        state = self.__dict__.copy()
        state["_pool"] = None
        return state


# ---------------------------------------------------------------------------- run
@dataclass
class TickRecord:
    """What happened in one tick (truth and estimate side by side, for plots)."""

    t: float
    phase: str
    error_px: float  # |x_o - x_od| left image, true projection
    x_true: np.ndarray  # (4,)
    x_meas: np.ndarray  # (4,)
    x_prime: np.ndarray | None  # predicted VSTIF (4,)
    x_prime_true: np.ndarray  # true VSTIF (4,)
    vstif_error_px: float
    jacobian_rel_error: float
    target_ok: bool
    u: np.ndarray
    tick_s: float
    notice: str = ""  # what the controller told the user this tick
    theta: np.ndarray | None = None  # measured joints, (n,) [rad]


@dataclass
class RunResult:
    """Summary of a run; ``to_json()`` gives the documented keys."""

    mode: str
    speed_mm_s: float
    model: str
    vision: str
    path: str
    landmarks: int
    latency: int
    noise_px: float
    seed: int
    duration_s: float
    mean_error_px: float
    max_error_px: float
    lost: bool
    lost_ticks: int
    steps: int
    vstif_error_px: float
    jacobian_rel_error: float
    tracker_error_px: float
    calibration_residual_px: float
    exploration_ticks: int
    wall_s: float
    realtime_factor: float
    tick_ms_mean: float = float("nan")
    tick_ms_first_min: float = float("nan")  # mean tick time over the first minute of tracking
    tick_ms_last_min: float = float("nan")  # ... and over the last minute
    rss_mb_start: float = float("nan")  # resident memory when the run was built
    rss_mb_end: float = float("nan")  # ... and at its end

    def to_json(self) -> dict:
        return asdict(self)


def _usable_cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _rss_mb() -> float:
    """Resident memory of this process [MB] (Linux /proc; NaN elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return float("nan")


class _Mean:
    __slots__ = ("n", "sum", "max")

    def __init__(self):
        self.n, self.sum, self.max = 0, 0.0, float("nan")

    def add(self, v: float) -> None:
        if v == v and abs(v) != float("inf"):
            self.n += 1
            self.sum += v
            self.max = v if not self.max >= v else self.max

    @property
    def mean(self) -> float:
        return self.sum / self.n if self.n else float("nan")


class RunStats:
    """Running statistics of the tracking phase: memory stays flat however long the run."""

    def __init__(self, window_ticks: int = 1800):
        self.err, self.vstif, self.jac, self.tracker, self.tick = _Mean(), _Mean(), _Mean(), _Mean(), _Mean()
        self.steps = 0
        self.lost_ticks = 0
        self.tick_first: list[float] = []
        self.tick_last: deque[float] = deque(maxlen=window_ticks)
        self._window = window_ticks

    def add(self, rec: "TickRecord", settled: bool) -> None:
        self.steps += 1
        self.tick.add(rec.tick_s)
        if len(self.tick_first) < self._window:
            self.tick_first.append(rec.tick_s)
        self.tick_last.append(rec.tick_s)
        if not rec.target_ok:
            self.lost_ticks += 1
        elif np.isfinite(rec.x_meas[:2]).all():
            self.tracker.add(float(np.hypot(*(rec.x_meas[:2] - rec.x_true[:2]))))
        if settled:
            self.err.add(rec.error_px)
            self.vstif.add(rec.vstif_error_px)
            self.jac.add(rec.jacobian_rel_error)


class Simulation:
    """World + vision + controller + latency pipeline for one run.

    Args:
        run: the run's configuration.
        jacobian_every: compute the true Jacobian (for the metric) every this many ticks.
        camera_thread: render vision: the right camera on a second thread; default: when
            this process may use more than one core. Runs are the same either way; a sweep
            that already keeps every core busy with one run each turns it off.
    """

    def __init__(self, run: RunConfig, jacobian_every: int = 3, camera_thread: bool | None = None):
        self.run_config = run
        seeds = np.random.SeedSequence(run.seed).spawn(3)
        self.world = World(run.world, np.random.default_rng(seeds[0]), dt=run.controller.dt)
        noise = run.world.pixel_noise
        if run.world.vision == "render":
            if camera_thread is None:
                camera_thread = _usable_cores() > 1
            self.vision = RenderVision(self.world, noise, np.random.default_rng(seeds[1]), seed=run.seed,
                                       camera_thread=camera_thread)
        else:
            self.vision = GeometricVision(self.world, noise, np.random.default_rng(seeds[1]))
        self.controller = AVSController(run.controller, self.world.joint_limits(), (run.world.width, run.world.height))
        pl, pr = self.vision.calibration_points()
        rect = self.controller.calibrate(pl, pr)
        self.calibration_residual_px = float(rect.calibration_residual_px)
        self._pipeline: deque[np.ndarray] = deque(np.zeros(self.world.n_joints) for _ in range(run.controller.latency_ticks))
        self.jacobian_every = jacobian_every
        self.tick_count = 0
        self.exploration_ticks = 0
        self._prev_target = self.world.target_position()
        self.records: list[TickRecord] = []
        #: keep every TickRecord (scripts, plots); long runs keep running statistics only
        self.keep_records = run.duration <= 600
        self.stats = RunStats()
        self.last_observation: Observation | None = None
        self._rss_start = _rss_mb()

    @property
    def dt(self) -> float:
        return self.run_config.controller.dt

    @property
    def tracking(self) -> bool:
        return self.controller.phase == "track"

    _FEATURES = tuple(f.name for f in dataclasses.fields(TrackedFeatures))

    def observe(self) -> Observation:
        """What the controller gets this tick; also kept as ``last_observation`` (for display)."""
        m = self.vision.measure()
        obs = Observation(t=self.world.t, theta=self.world.q.copy(), **{k: getattr(m, k) for k in self._FEATURES})
        self.last_observation = obs
        return obs

    #: Settings that :meth:`apply` changes on a running simulation.
    LIVE_SETTINGS = ("speed_mm_s", "noise_px", "path", "mode", "model", "gain", "rho", "latency_ticks")

    def apply(self, **changes) -> RunConfig:
        """Change settings between ticks (the demo's sliders); validated before anything changes.

        World settings: ``speed_mm_s``, ``noise_px``, ``path`` (the target restarts at the
        start of the new path). Controller settings: ``mode``, ``model``, ``gain``, ``rho``,
        ``latency_ticks``. Raises ``ConfigError`` (and changes nothing) on a bad value.
        """
        unknown = set(changes) - set(self.LIVE_SETTINGS)
        if unknown:
            raise ConfigError(f"cannot change {', '.join(sorted(unknown))} on a running simulation")
        new = self.run_config.with_(**changes)  # validates the whole configuration
        w = self.world
        if new.world.path != self.run_config.world.path:
            w.set_path(new.world.path, np.random.default_rng(self.run_config.seed))
        w.config = new.world
        self.vision.noise_px = new.world.pixel_noise
        ctrl = {k: v for k, v in changes.items() if k in AVSController.LIVE_SETTINGS}
        if ctrl:
            self.controller.set_params(**ctrl)
        ticks = new.controller.latency_ticks
        while len(self._pipeline) < ticks:
            self._pipeline.appendleft(np.zeros(self.world.n_joints))
        while len(self._pipeline) > ticks:
            self._pipeline.popleft()
        self.run_config = new
        return new

    def tick(self) -> TickRecord:
        t0 = time.perf_counter()
        w = self.world
        obs = self.observe()
        was_tracking = self.tracking
        u = self.controller.step(obs)
        x_true, x_prime_true = w.true_features(np.stack([w.target_position(), self._prev_target]))
        st = self.controller.status
        vstif_err = float("nan")
        if st.x_prime is not None and was_tracking:
            vstif_err = math.hypot(*(st.x_prime[:2] - x_prime_true[:2]).tolist())
        j_err = float("nan")
        if was_tracking and self.tick_count % self.jacobian_every == 0 and self.controller.J is not None:
            J_true = w.true_jacobian()
            j_err = float(np.linalg.norm(self.controller.J - J_true) / np.linalg.norm(J_true))
        x_od = self.controller.x_od
        err = math.hypot(*(x_true[:2] - x_od[:2]).tolist())
        phase = "track" if was_tracking else "explore"
        # the latency pipeline: the command leaving it moves the arm
        self._pipeline.append(u)
        u_apply = self._pipeline.popleft()
        self._prev_target = w.target_position()
        w.step(u_apply)
        if not was_tracking and self.tracking:
            # exploration finished: the target starts moving now
            self.exploration_ticks = self.tick_count + 1
            w.target_moving = True
        self.tick_count += 1
        rec = TickRecord(obs.t, phase, err, x_true, obs.x_o, None if st.x_prime is None else st.x_prime.copy(),
                         x_prime_true, vstif_err, j_err, obs.target_ok, u.copy(), time.perf_counter() - t0, st.notice, obs.theta)
        if self.keep_records:
            self.records.append(rec)
        if phase == "track":
            self.stats.add(rec, settled=(w.t_track - self.dt) >= self.run_config.settle_s - 1e-9)
        return rec

    def run(self, progress=None, max_explore_ticks: int = 600) -> RunResult:
        """Explore, then track for the configured duration; returns the summary. The
        compiled kernels are made ready first (:func:`warm_up`), outside the wall time."""
        warm_up()
        t0 = time.perf_counter()
        while not self.tracking:
            self.tick()
            if self.tick_count > max_explore_ticks:
                raise AVSError("the controller did not finish exploring (is the target tracked at the start?)")
        n_track = int(round(self.run_config.duration / self.dt))
        for i in range(n_track):
            self.tick()
            if progress is not None:
                progress(i + 1, n_track)
        return self.summary(time.perf_counter() - t0)

    def summary(self, wall_s: float) -> RunResult:
        rc = self.run_config
        s = self.stats
        sim_s = self.tick_count * self.dt
        return RunResult(
            mode=rc.controller.mode, speed_mm_s=float(rc.world.speed_mm_s), model=rc.controller.model,
            vision=rc.world.vision, path=rc.world.path, landmarks=rc.world.landmarks,
            latency=rc.controller.latency_ticks, noise_px=rc.world.pixel_noise, seed=rc.seed,
            duration_s=float(rc.duration),
            mean_error_px=s.err.mean, max_error_px=s.err.max,
            lost=s.lost_ticks > 0, lost_ticks=int(s.lost_ticks), steps=s.steps,
            vstif_error_px=s.vstif.mean, jacobian_rel_error=s.jac.mean, tracker_error_px=s.tracker.mean,
            calibration_residual_px=self.calibration_residual_px,
            exploration_ticks=self.exploration_ticks,
            wall_s=float(wall_s), realtime_factor=float(sim_s / wall_s) if wall_s > 0 else float("inf"),
            tick_ms_mean=s.tick.mean * 1e3,
            tick_ms_first_min=float(np.mean(s.tick_first)) * 1e3 if s.tick_first else float("nan"),
            tick_ms_last_min=float(np.mean(s.tick_last)) * 1e3 if s.tick_last else float("nan"),
            rss_mb_start=self._rss_start, rss_mb_end=_rss_mb(),
        )


_warmed_up: set[str] = set()
_warming = False


def warm_up(vision: str = "geometric") -> float:
    """Make the compiled kernels ready: numba compiles them on first use (the controller's
    about 35 s on a 2-core machine, the renderer's about 6 s; once per install, the result
    is cached beside the package) and loads them from that cache later (about 0.5 s).
    This runs a short geometric-vision simulation, and with ``vision="render"`` also sets
    up a rendered one, once per process each, so that the first real run or the demo's
    first tick does not pay for it. Returns the seconds it took (0 once done)."""
    global _warming
    todo = [v for v in ("geometric", "render") if (v == "geometric" or vision == "render") and v not in _warmed_up]
    if not todo or _warming:  # done, or this is the warm-up's own run
        return 0.0
    t0 = time.perf_counter()
    _warming = True
    try:
        for v in todo:
            sim = Simulation(RunConfig(duration=0.1, settle_s=0.0, seed=0).with_(vision=v))  # renders its first frames
            if v == "geometric":
                sim.run()
            _warmed_up.add(v)
    finally:
        _warming = False
    return time.perf_counter() - t0


def run_once(run: RunConfig, progress=None) -> RunResult:
    """Build and run one simulation."""
    return Simulation(run).run(progress=progress)
