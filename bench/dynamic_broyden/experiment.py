"""Dynamic Broyden without landmarks: what the joint estimate of [J | v] does (docs/dynamic_broyden.md).

Two experiments, both seeded, both printed as tables (and with ``--json`` as strict JSON):

A. Closed loop on a linear plant ``x(k+1) = x(k) + (J u + v(t)) T``: a 4 x 7 Jacobian of the
   panda rig's size, a target image velocity of 130 px/s in x of both images (the line path
   at ~600 mm/s) reversing every second, 0.3 px measurement noise, one tick of latency, the
   control law of eq. 29 with the config's defaults. Variants: the truth fed in (what perfect
   landmarks would give), conventional (RLS on the whole change, no feed-forward), dynamic
   RLS and Broyden plain, with a larger prior covariance for v, with slower forgetting, and
   with a dither added to the command (persistent excitation).

B. The project's simulation (panda, geometric vision, default noise, line path), run by the
   conventional controller; its observations are replayed through the dynamic estimators
   (open loop: they do not move the arm) and their J and v compared with the world's true
   Jacobian and the target's true image velocity.

Usage: ``python bench/dynamic_broyden/experiment.py [--seeds 5] [--json]``
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from avs_viz.config import ControllerConfig, RunConfig
from avs_viz.controller.control import servo_command
from avs_viz.controller.dynamic_broyden import DynamicBroyden, DynamicRLS, target_random_walk
from avs_viz.controller.jacobian import RLSJacobian
from avs_viz.sim import Simulation

M, N = 4, 7


def excitation_rank(window: np.ndarray, rtol: float = 0.05) -> int:
    """Directions the regressors of a window span: singular values above ``rtol`` of the
    largest, with ``dt`` scaled to the joints' typical step so that units do not decide."""
    w = np.asarray(window, dtype=float)
    scale = np.append(np.ones(w.shape[1] - 1), np.linalg.norm(w[:, :-1], axis=1).mean() / w[0, -1])
    s = np.linalg.svd(w * scale, compute_uv=False)
    return int((s > rtol * s[0]).sum())


# ---------------------------------------------------------------------------- A: linear plant
def linear_plant(seed: int):
    rng = np.random.default_rng(seed)
    J = rng.normal(0.0, 300.0, (M, N))
    J[3] = J[1] + rng.normal(0.0, 10.0, N)  # y2 ~ y1: the near-duplicate rows of a stereo pair
    J0 = J + rng.normal(0.0, 0.05 * 300.0, (M, N))  # the exploration's estimate, ~5 % off
    return rng, J, J0


def target_velocity(t: float, reversing: bool = True) -> np.ndarray:
    """130 px/s along x in both images, reversing every second (instantly, as the line path)
    or (``reversing=False``) constant."""
    s = 1.0 if not reversing or math.floor(t) % 2 == 0 else -1.0
    return s * np.array([130.0, 0.0, 130.0, 0.0])


Q_V = target_random_walk(ControllerConfig())  # 200: the extended mode's target-motion model

VARIANTS = {
    "truth fed in": {},
    "conventional": {},
    "dynamic RLS (published, q_v = 0)": {"rho": 0.97},
    "dynamic RLS, p0_v = 1/T^2": {"rho": 0.97, "p0_v": 900.0},
    "dynamic RLS, rho = 0.995": {"rho": 0.995},
    "dynamic RLS, dither 0.05 rad/s": {"rho": 0.97, "dither": 0.05},
    f"dynamic RLS, q_v = {Q_V:.0f}": {"rho": 0.97, "q_v": Q_V},
    f"dynamic RLS, q_v = {Q_V:.0f}, dither": {"rho": 0.97, "q_v": Q_V, "dither": 0.05},
    "dynamic Broyden": {},
}


def run_linear(
    variant: str, seed: int, reversing: bool = True, duration: float = 20.0, noise_px: float = 0.3, settle: float = 1.0
) -> dict:
    c = ControllerConfig(null_gain=0.0)
    T = c.dt
    rng, J, J0 = linear_plant(seed)
    opts = VARIANTS[variant]
    if variant.startswith("dynamic RLS"):
        est = DynamicRLS(
            J0, dt=T, rho=opts["rho"], p0=c.p0, p0_v=opts.get("p0_v"), q_v=opts.get("q_v", 0.0), trace_max=c.trace_max
        )
    elif variant == "dynamic Broyden":
        est = DynamicBroyden(J0, dt=T, alpha=c.broyden_alpha)
    elif variant == "conventional":
        est = RLSJacobian(J0, rho=c.rho, p0=c.p0, trace_max=c.trace_max)
    else:
        est = None
    dither = opts.get("dither", 0.0)
    x_od = np.array([320.0, 240.0, 320.0, 240.0])
    x = x_od.copy()
    theta = np.zeros(N)
    pending = [np.zeros(N)] * c.latency_ticks
    prev = None
    err, j_err, v_err, ranks, window = [], [], [], [], []
    for k in range(int(round(duration / T))):
        t = k * T
        v_true = target_velocity(t, reversing)
        x_meas = x + rng.normal(0.0, noise_px, M)
        if prev is not None and est is not None:
            d = theta - prev[0]
            est.update(d, x_meas - prev[1])
            window = (window + [np.append(d, T)])[-30:]
        if est is None:
            J_hat, v_hat = J, v_true
        elif variant == "conventional":
            J_hat, v_hat = est.J, None
        else:
            J_hat, v_hat = est.J, est.v
        u, _ = servo_command(c, J_hat, x_od, x_meas, theta, v_hat, pending, None)
        if dither:
            u = u + rng.normal(0.0, dither, N)
        pending.append(u)
        applied = pending.pop(0)
        prev = (theta, x_meas)
        x = x + (J @ applied + v_true) * T
        theta = theta + applied * T
        if t >= settle:
            err.append(math.hypot(*(x[:2] - x_od[:2])))
            if est is not None:
                j_err.append(np.linalg.norm(J_hat - J) / np.linalg.norm(J))
            if v_hat is not None and est is not None:
                v_err.append(np.linalg.norm(v_hat - v_true))
            if len(window) == 30:
                ranks.append(excitation_rank(np.array(window)))
    return {
        "variant": variant,
        "seed": seed,
        "reversing": reversing,
        "mean_error_px": _mean(err),
        "max_error_px": float(np.max(err)),
        "jacobian_rel_error": _mean(j_err),
        "v_error_px_s": _mean(v_err),
        "excitation_rank": _mean(ranks),
    }


def _mean(a: list) -> float | None:
    """The mean, or ``None`` (not applicable) for an empty list."""
    return float(np.mean(a)) if a else None


# ---------------------------------------------------------------------------- B: simulation replay
REPLAYED = ("dynamic RLS (q_v = 0)", f"dynamic RLS, q_v = {Q_V:.0f}", "dynamic Broyden")


def run_replay(speed: float, seed: int = 0, duration: float = 20.0) -> dict:
    rc = RunConfig().with_(mode="conventional", vision="geometric", speed_mm_s=speed, duration=duration, seed=seed)
    sim = Simulation(rc)
    T = sim.dt
    sim.explore()
    J0 = sim.controller.J
    ests = dict(zip(REPLAYED, (DynamicRLS(J0, dt=T), DynamicRLS(J0, dt=T, q_v=Q_V), DynamicBroyden(J0, dt=T))))
    rows = {name: {"j": [], "v": []} for name in ests}
    conv_j, v_norm, ranks, window = [], [], [], []
    prev = None
    w = sim.world.truth
    for k in range(int(round(duration / T))):
        obs = sim.observe()
        J_true = w.true_jacobian()
        # the target now and where it was a tick ago, both seen from the arm's pose now (the
        # simulation's own truth for its VSTIF metric)
        x_true, x_prime_true = w.true_features(np.stack([w.target_position(), sim._prev_target]))
        v_true = (x_true - x_prime_true) / T  # the target's own image motion this tick [px/s]
        if prev is not None and obs.target_ok and prev.target_ok:
            d = obs.theta - prev.theta
            window = (window + [np.append(d, T)])[-30:]
            for est in ests.values():
                est.update(d, obs.x_o - prev.x_o)
        if k * T >= 1.0:
            for name, est in ests.items():
                rows[name]["j"].append(np.linalg.norm(est.J - J_true) / np.linalg.norm(J_true))
                rows[name]["v"].append(np.linalg.norm(est.v - v_true))
            conv_j.append(np.linalg.norm(sim.controller.J - J_true) / np.linalg.norm(J_true))
            v_norm.append(np.linalg.norm(v_true))
            if len(window) == 30:
                ranks.append(excitation_rank(np.array(window)))
        prev = obs
        _tick_with(sim, obs)
    out = {
        "speed_mm_s": speed,
        "seed": seed,
        "true_v_px_s": float(np.mean(v_norm)),
        "conventional_jacobian_rel_error": float(np.mean(conv_j)),
        "excitation_rank": float(np.mean(ranks)),
    }
    for name, r in rows.items():
        out[name] = {"jacobian_rel_error": float(np.mean(r["j"])), "v_error_px_s": float(np.mean(r["v"]))}
    return out


def _tick_with(sim: Simulation, obs) -> None:
    """One tick of ``sim`` driven by the observation already taken (the replay read it first)."""
    observe = sim.observe
    sim.observe = lambda: obs
    try:
        sim.tick()
    finally:
        sim.observe = observe


# ---------------------------------------------------------------------------- report
def _median(rows: list[dict], key: str) -> float:
    """Median of ``key`` over ``rows`` (NaN, for the table only, where not applicable)."""
    values = [r[key] for r in rows if r[key] is not None]
    return float(np.median(values)) if values else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5, help="linear-plant seeds (0..seeds-1)")
    ap.add_argument("--json", action="store_true", help="print strict JSON instead of tables")
    args = ap.parse_args(argv)
    linear = [run_linear(v, s) for v in VARIANTS for s in range(args.seeds)]
    linear += [run_linear(v, s, reversing=False) for v in VARIANTS for s in range(args.seeds)]
    replay = [run_replay(speed) for speed in (150.0, 600.0, 1200.0)]
    if args.json:
        print(json.dumps({"linear_plant": linear, "simulation_replay": replay}, allow_nan=False, indent=1))
        return 0
    for reversing in (True, False):
        what = "reversing every second" if reversing else "constant"
        print(f"A. linear plant, closed loop, target image velocity 130 px/s {what}; median over {args.seeds} seeds")
        print(
            f"{'variant':38s} {'mean |e| px':>11s} {'max |e| px':>10s} {'|dJ|/|J|':>9s} {'|dv| px/s':>9s} "
            f"{'rank/8':>6s}"
        )
        for v in VARIANTS:
            rs = [r for r in linear if r["variant"] == v and r["reversing"] == reversing]
            med = {
                k: _median(rs, k)
                for k in ("mean_error_px", "max_error_px", "jacobian_rel_error", "v_error_px_s", "excitation_rank")
            }
            print(
                f"{v:38s} {med['mean_error_px']:11.2f} {med['max_error_px']:10.1f} {med['jacobian_rel_error']:9.3f} "
                f"{med['v_error_px_s']:9.1f} {med['excitation_rank']:6.2f}"
            )
        print()
    print("B. simulation (panda, geometric vision, line path, seed 0, 20 s), conventional controller's observations")
    for r in replay:
        print(
            f"  {r['speed_mm_s']:.0f} mm/s: true |v| {r['true_v_px_s']:.1f} px/s, excitation rank "
            f"{r['excitation_rank']:.2f}/8, conventional |dJ|/|J| {r['conventional_jacobian_rel_error']:.3f}"
        )
        for name in REPLAYED:
            e = r[name]
            print(f"    {name:28s} |dJ|/|J| {e['jacobian_rel_error']:.3f}   |dv| {e['v_error_px_s']:.1f} px/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
