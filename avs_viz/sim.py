"""One run: a world, the controller and the metrics, tick by tick.

The run talks to its world through :class:`avs_viz.interface.World` only (built by
:func:`avs_viz.worlds.make_world`, or handed in: your own arm and cameras). The loop
per tick ``k`` (period ``T``):

1. the world senses (``world.sense()``: render + template tracking, or projection + noise),
   unless the image pair is lost (``frame_drop``; ``None``): then neither the tracker nor
   the controller sees anything this tick;
2. the controller turns the :class:`~avs_viz.interface.Observation` into a command;
3. the command joins the world's queue (``world.command(u, t_image)``): it takes effect the
   true delay after its image (``plant_delay_s``, or the controller's ``latency_ticks``
   when that is not given), and ``world.step()`` moves the arm over the tick;
4. the metrics compare against the world's truth (``world.truth``, never fed back); a
   world without truth (a real arm) reports no error metrics (``null``).

Before tracking starts the controller explores with small joint moves while the target
stands still (its initial Jacobian); the target's clock starts when tracking does, and the
metrics skip ``settle_s`` after that.

Calibration (``docs/calibration.md``): the rig is rigid, so one fundamental matrix holds at
every pose. The marks seen by both cameras are gathered through vision (with its noise) at
the start pose and at every exploration pose, and pooled into one robust calibration
(:meth:`AVSController.calibrate_views`) when exploration ends, before the first extended
tracking tick. If the pool does not calibrate, the run does not stop: it tracks as
conventional AVS, with a notice, gathering a view per tick and retrying every
``CALIBRATION_RETRY_TICKS`` ticks, and turns extended once a calibration succeeds. The
other modes need no rectification: they calibrate only when switched to extended.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .config import RunConfig, config_dict, live_names, plant_preset
from .controller.control import AVSController
from .errors import AVSError, ConfigError, RectificationError
from .interface import Observation, World
from .metrics import RunResult, RunStats, TickRecord, _rss_mb, format_summary
from .worlds import make_world, mujoco_version

#: the run loop; its records and summary are :mod:`avs_viz.metrics`' (here too, as before)
__all__ = ["RunResult", "RunStats", "Simulation", "TickRecord", "format_summary", "run_once"]


def _resolved_delay(run: RunConfig) -> RunConfig:
    """``run`` with the true delay given: a ``plant_delay_s`` of ``None`` becomes the controller's
    ``latency_ticks * dt`` (the ideal world: the controller is told the truth). From then on
    ``latency_ticks`` is only what the controller assumes; a live change of it leaves the delay."""
    if run.world.plant_delay_s is not None:
        return run
    c = run.controller
    return run.with_(plant_delay_s=c.latency_ticks * c.dt)


class Simulation:
    """A world (:class:`~avs_viz.interface.World`) + the controller + the metrics for one run.

    Args:
        run: the run's configuration.
        jacobian_every: compute the true Jacobian (for the metric) every this many ticks.
        camera_thread: render vision: the right camera on a second thread; default: when
            this process may use more than one core. Runs are the same either way; a sweep
            that already keeps every core busy with one run each turns it off.
        world: the world to run in (your own arm and cameras); default: the one
            :func:`~avs_viz.worlds.make_world` builds from ``run``. A world whose
            ``truth`` is ``None`` runs the same and reports no error metrics.
    """

    def __init__(
        self,
        run: RunConfig,
        jacobian_every: int = 3,
        camera_thread: bool | None = None,
        world: World | None = None,
    ):
        run = _resolved_delay(run)
        self.run_config = run
        # the world's streams (docs/design.md, "Determinism"): the layout, the vision's noise,
        # (unused), the frame drops, the calibration views after the start pose's
        # a sixth child, the scenario's (world.vary_scene), leaves the five before it as they were
        seeds = np.random.SeedSequence(run.seed).spawn(6)
        self.world: World = make_world(run, seeds, camera_thread) if world is None else world
        self.controller = AVSController(run.controller, self.world.joint_limits(), self.world.image_size)
        #: ``[(pts_left, pts_right), ...]``: the marks seen at each pose so far, the start pose first
        self.calibration_views: list[tuple[np.ndarray, np.ndarray]] = [self.world.calibration_marks()]
        self.calibration_residual_px = float("nan")  # of the rectification in use; NaN: none yet
        self.calibration_error = ""  # why the last calibration failed ("" if none did)
        self.uncalibrated_ticks = 0
        self._calibration_views_used = 0
        self._explore_views = 1  # views up to the end of exploration (kept when the list is full)
        self._awaiting_calibration = False  # extended requested, running conventional meanwhile
        self.jacobian_every = jacobian_every
        self.tick_count = 0
        self.exploration_ticks = 0
        self._t_tracked = 0.0  # tracking time so far [s]
        if run.world.moving_start:  # the target does not wait for the exploration to end
            self.world.start_target()
        truth = self.world.truth
        self._prev_target = None if truth is None else truth.target_position()  # for the true VSTIF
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

    def observe(self) -> Observation | None:
        """What the controller gets this tick (``world.sense()``; ``None``: the image pair was
        lost); the last one seen is kept as ``last_observation`` (for display)."""
        obs = self.world.sense()
        if obs is not None:
            self.last_observation = obs
        return obs

    #: Settings that :meth:`apply` changes on a running simulation (``config.LIVE_SETTINGS``).
    LIVE_SETTINGS = live_names()

    def apply(self, **changes) -> RunConfig:
        """Change settings between ticks (the demo's sliders); validated before anything changes.

        Any of ``config.LIVE_SETTINGS``: world settings (a new ``path`` restarts the target at
        its start) and controller settings (handed to the controller's ``set_params``).
        Raises ``ConfigError`` (and changes nothing) on a bad value.
        """
        unknown = set(changes) - set(self.LIVE_SETTINGS)
        if unknown:
            raise ConfigError(f"cannot change {', '.join(sorted(unknown))} on a running simulation")
        if "plant" in changes:  # a preset sets all its values; a value given with it overrides it
            changes = {**plant_preset(changes["plant"]), **changes}
        new = _resolved_delay(self.run_config.with_(**changes))  # validates the whole configuration
        c = self.controller
        if changes.get("mode") == "extended" and c.phase == "track" and c.rectifier is None and not self.calibrate():
            raise AVSError(
                f"extended mode needs the rectification: the calibration from {len(self.calibration_views)} "
                f"views failed ({self.calibration_error})"
            )
        self.world.apply(new.world)  # may refuse (a speed the reversals cannot reach): nothing changed yet
        ctrl = {k: v for k, v in changes.items() if k in live_names("controller")}
        if ctrl:
            self.controller.set_params(**ctrl)
            if "mode" in ctrl:
                self._awaiting_calibration = False  # the mode asked for is the mode run
        self.run_config = new
        return new

    #: an extended run whose calibration failed retries it every this many tracking ticks
    CALIBRATION_RETRY_TICKS = 15
    #: the most poses pooled (the oldest after the exploration's are dropped first)
    CALIBRATION_MAX_VIEWS = 200

    def calibrate(self) -> bool:
        """Calibrate the controller from every view gathered so far (pooled, robust); ``True``
        when it succeeded. A failure keeps the views, the previous rectification (if any) and
        its reason in ``calibration_error``."""
        try:
            rect = self.controller.calibrate_views(self.calibration_views)
        except RectificationError as e:
            self.calibration_error = str(e)
            return False
        self.calibration_error = ""
        self.calibration_residual_px = float(rect.calibration_residual_px)
        self._calibration_views_used = len(self.calibration_views)
        return True

    def _calibration_tick(self, explored: bool, dropped: bool) -> str:
        """Gather this pose's view while the controller needs a rectification it has not got;
        calibrate when exploration ends (``explored``) in extended mode, retry while waiting.
        Returns the notice for the user ("" if none)."""
        ctrl = self.controller
        if ctrl.rectifier is not None or dropped:
            return ""
        views = self.calibration_views
        if ctrl.phase == "explore" or explored or self._awaiting_calibration:
            views.append(self.world.calibration_marks())
            if len(views) > self.CALIBRATION_MAX_VIEWS:
                # keep the exploration's views, drop the oldest after them (while exploring, the
                # oldest after the start pose's: a long exploration keeps its newest)
                del views[self._explore_views]
            if explored:
                # the start pose's and the exploration's (drops skip some), leaving at least a
                # quarter of the list to turn over while a run waits for a calibration
                self._explore_views = min(len(views), self.CALIBRATION_MAX_VIEWS - self.CALIBRATION_MAX_VIEWS // 4)
        if explored and ctrl.config.mode == "extended":
            if self.calibrate():
                return ""
            ctrl.set_params(mode="conventional")  # the run starts; extended once calibrated
            self._awaiting_calibration = True
        elif self._awaiting_calibration:
            self.uncalibrated_ticks += 1
            if self.uncalibrated_ticks % self.CALIBRATION_RETRY_TICKS == 0 and self.calibrate():
                ctrl.set_params(mode="extended")
                self._awaiting_calibration = False
                return f"calibrated from {len(views)} views: extended AVS from the next tick"
        if not self._awaiting_calibration:
            return ""
        return (
            f"extended AVS not calibrated ({self.calibration_error}): conventional AVS until a "
            f"calibration from more views succeeds ({len(views)} so far)"
        )

    def tick(self) -> TickRecord:
        t0 = time.perf_counter()
        w, truth = self.world, self.world.truth
        was_tracking = self.tracking
        obs = self.observe()
        dropped = obs is None
        if dropped:  # the image pair is lost: the tracker and the controller see nothing this tick
            obs = self.last_observation
            u = np.full(w.n_joints, np.nan)
        else:
            u = self.controller.step(obs)
        note = self._calibration_tick(not was_tracking and self.tracking, dropped)
        st = self.controller.status
        if note:
            st.notice = f"{note}; {st.notice}" if st.notice else note
        vstif_err = j_err = err = float("nan")
        if truth is None:  # a real arm: nothing to compare against
            x_true = x_prime_true = np.full(4, np.nan)
        else:
            # the true feature now, and the true VSTIF: the target's position a tick ago, seen now
            x_true, x_prime_true = truth.true_features(np.stack([truth.target_position(), self._prev_target]))
            if st.x_prime is not None and was_tracking and not dropped:
                vstif_err = math.hypot(*(st.x_prime[:2] - x_prime_true[:2]).tolist())
            if was_tracking and self.tick_count % self.jacobian_every == 0 and self.controller.J is not None:
                J_true = truth.true_jacobian()
                j_err = float(np.linalg.norm(self.controller.J - J_true) / np.linalg.norm(J_true))
            x_od = self.controller.x_od
            err = math.hypot(*(x_true[:2] - x_od[:2]).tolist())
        phase = "track" if was_tracking else "explore"
        # the command takes effect the world's delay after its image (a lost pair: the last one holds)
        if not dropped:
            w.command(u, obs.t)
        if truth is not None:
            self._prev_target = truth.target_position()
        w.step()
        applied = w.last_step
        if not was_tracking and self.tracking:
            # exploration finished: the target starts moving now
            self.exploration_ticks = self.tick_count + 1
            w.start_target()
        self.tick_count += 1
        if dropped:
            x_meas, target_ok = np.full(4, np.nan), obs is None or obs.target_ok
            rec = TickRecord(
                w.t - self.dt,
                phase,
                err,
                x_true,
                x_meas,
                None,
                x_prime_true,
                vstif_err,
                j_err,
                target_ok,
                u,
                time.perf_counter() - t0,
                "",
                np.full(w.n_joints, np.nan),
                applied.excess_rad,
                applied.speed_frac,
                0,
                None,
                dropped=True,
            )
        else:
            rec = TickRecord(
                obs.t,
                phase,
                err,
                x_true,
                obs.x_o,
                None if st.x_prime is None else st.x_prime.copy(),
                x_prime_true,
                vstif_err,
                j_err,
                obs.target_ok,
                u.copy(),
                time.perf_counter() - t0,
                st.notice,
                obs.theta,
                applied.excess_rad,
                applied.speed_frac,
                int(st.guard_clipped),
                None if st.u_raw is None else st.u_raw.copy(),
            )
        if self.keep_records:
            self.records.append(rec)
        self.stats.errors.append(rec.error_px)  # every tick's, exploration's too (startup_s)
        if phase == "track":
            self._t_tracked += self.dt  # the tracking time after this tick (the target's clock, waiting)
            self.stats.add(rec, settled=(self._t_tracked - self.dt) >= self.run_config.settle_s - 1e-9)
        return rec

    def explore(self, max_ticks: int | None = None) -> None:
        """Tick until the controller tracks (its exploration, and any restart of it).

        ``max_ticks`` (default: three times the longest exploration the controller's settings
        allow) bounds the ticks run so far: past it ``AVSError`` is raised."""
        if max_ticks is None:
            max_ticks = 3 * self.controller.longest_exploration_ticks()
        while not self.tracking:
            self.tick()
            if self.tick_count > max_ticks:
                raise AVSError(
                    f"the controller did not finish exploring in {max_ticks} ticks (is the target "
                    "tracked at the start?)"
                )

    def run(self, progress=None, max_explore_ticks: int | None = None) -> RunResult:
        """Explore (:meth:`explore`, bounded by ``max_explore_ticks``), then track for the
        configured duration; returns the summary."""
        t0 = time.perf_counter()
        self.explore(max_explore_ticks)
        n_track = int(round(self.run_config.duration / self.dt))
        for i in range(n_track):
            self.tick()
            if progress is not None:
                progress(i + 1, n_track)
        return self.summary(time.perf_counter() - t0)

    def _posture_offset(self) -> float:
        """The largest joint's distance from the start posture now [rad], from the world's truth
        (NaN without it)."""
        truth = self.world.truth
        if truth is None:
            return float("nan")
        return float(np.max(np.abs(np.asarray(truth.q) - truth.q0)))

    def summary(self, wall_s: float) -> RunResult:
        rc = self.run_config
        wc = rc.world
        s = self.stats
        sim_s = self.tick_count * self.dt
        return RunResult(
            mode=rc.controller.mode,
            speed_mm_s=float(rc.world.speed_mm_s),
            model=rc.controller.model,
            vision=rc.world.vision,
            path=rc.world.path,
            landmarks=rc.world.landmarks,
            latency=rc.controller.latency_ticks,
            noise_px=rc.world.pixel_noise,
            seed=rc.seed,
            duration_s=float(rc.duration),
            mean_error_px=s.err.mean,
            max_error_px=s.err.max,
            lost=s.lost_ticks > 0,
            lost_ticks=int(s.lost_ticks),
            steps=s.steps,
            vstif_error_px=s.vstif.mean,
            jacobian_rel_error=s.jac.mean,
            tracker_error_px=s.tracker.mean,
            calibration_residual_px=self.calibration_residual_px,
            exploration_ticks=self.exploration_ticks,
            wall_s=float(wall_s),
            realtime_factor=float(sim_s / wall_s) if wall_s > 0 else float("inf"),
            tick_ms_mean=s.tick.mean * 1e3,
            tick_ms_first_min=float(np.mean(s.tick_first)) * 1e3 if s.tick_first else float("nan"),
            tick_ms_last_min=float(np.mean(s.tick_last)) * 1e3 if s.tick_last else float("nan"),
            rss_mb_start=self._rss_start,
            rss_mb_end=_rss_mb(),
            past_limit_ticks=int(s.past_limit_ticks),
            over_speed_ticks=int(s.over_speed_ticks),
            guard_clipped_ticks=int(s.guard_clipped_ticks),
            plant=wc.plant,
            # in MuJoCo the lag and the acceleration are the arm's own dynamics: not applicable
            servo_lag_ms=wc.servo_tau_s * 1e3 if wc.engine == "kinematic" else float("nan"),
            accel_limit=float(wc.accel_limit) if wc.engine == "kinematic" else float("nan"),
            plant_delay_ms=float(wc.plant_delay_s) * 1e3,
            exposure_ms=wc.exposure_s * 1e3,
            distortion_k1=float(wc.distortion_k1),
            target_accel=float(wc.target_accel),
            frame_drop=float(wc.frame_drop),
            frames_dropped=int(s.frames_dropped),
            calibration_views=self._calibration_views_used,
            uncalibrated_ticks=self.uncalibrated_ticks,
            startup_s=s.startup_s(self.dt),
            world=wc.engine,
            mujoco_version=mujoco_version() if wc.engine == "mujoco" else None,
            config=config_dict(rc),
            started=True,
            posture_offset_rad=self._posture_offset(),
        )

    def close(self) -> None:
        """Release the world's threads and devices (render vision's second camera thread)."""
        self.world.close()


def run_once(run: RunConfig, progress=None) -> RunResult:
    """Build and run one simulation."""
    return Simulation(run).run(progress=progress)
