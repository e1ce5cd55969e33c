"""The feed-forward weighed by how well it predicts (controller.ff_weight, ``ff_weigh``)."""

import numpy as np
import pytest

from avs_viz.config import resolve
from avs_viz.controller.config import CONTROLLER_PRESETS, ControllerConfig
from avs_viz.controller.ff_weight import FeedForwardWeight, lead_ticks
from avs_viz.errors import ConfigError
from avs_viz.sim import Simulation


def reference_target(pairs, window, span, prior):
    """The least-squares weight from the whole history at once: the judgement ``k`` sums the
    last ``span`` pairs up to ``k``, weighted ``lam^(K-k)``, plus the prior; clipped."""
    lam = 1.0 - 1.0 / window
    p = np.array([q[0] for q in pairs])
    o = np.array([q[1] for q in pairs])
    K = len(pairs)
    po = prior * lam**K
    pp = prior * lam**K
    for k in range(K):
        p_sum = p[max(0, k - span + 1) : k + 1].sum(0)
        o_sum = o[max(0, k - span + 1) : k + 1].sum(0)
        po = po + lam ** (K - 1 - k) * p_sum * o_sum
        pp = pp + lam ** (K - 1 - k) * p_sum * p_sum
    return np.clip(po / pp, 0.0, 1.0)


@pytest.mark.parametrize("span", [1, 4])
def test_the_weight_follows_the_clipped_least_squares_fit_of_the_predictions_on_what_came(span):
    rng = np.random.default_rng(3)
    m, lead, window = 4, 3, 12.0
    w = FeedForwardWeight(m, window, span)
    preds, pairs = [], []
    alpha = np.ones(m)
    gains = np.array([0.5, 1.0, -0.7, 2.0])  # what the observations are of the predictions, per coordinate
    for k in range(120):
        if k >= lead:  # the prediction issued lead ticks ago is judged against this tick's observation
            o = gains * preds[k - lead] + rng.normal(0.0, 5.0, m)
            pairs.append((preds[k - lead], o))
            target = reference_target(pairs, window, span, w.PRIOR_PX_S**2)
            alpha = alpha + (target - alpha) / window  # followed with the window's time constant
            np.testing.assert_allclose(w.observe(o), alpha, rtol=1e-12)
        p = rng.normal(0.0, 100.0, m)
        preds.append(p)
        w.issue(p, lead)
    assert 0.3 < alpha[0] < 0.7 and alpha[1] > 0.8 and alpha[2] < 0.01 and alpha[3] > 0.99


def test_the_weight_starts_at_one_skips_unobserved_ticks_and_resets():
    w = FeedForwardWeight(2, 10.0)
    p, o1, o2 = np.array([100.0, 100.0]), np.array([-100.0, 50.0]), np.array([100.0, 100.0])
    np.testing.assert_array_equal(w.alpha, [1.0, 1.0])
    w.issue(p, 2)  # tick 0, due at tick 2
    np.testing.assert_array_equal(w.observe(o1), [1.0, 1.0])  # tick 1: nothing due
    w.issue(p, 2)  # tick 1, due at 3
    alpha = w.observe(o1)  # tick 2: the first prediction judged
    expected = 1.0 + (reference_target([(p, o1)], 10.0, 1, w.PRIOR_PX_S**2) - 1.0) / 10.0
    np.testing.assert_allclose(alpha, expected, rtol=1e-12)
    assert alpha[0] < alpha[1] < 1.0
    w.issue(p, 2)  # tick 2, due at 4; tick 3 observes nothing: the second prediction goes unjudged
    w.issue(p, 2)  # tick 3, due at 5
    alpha = w.observe(o2)  # tick 4: the third prediction judged
    expected = expected + (reference_target([(p, o1), (p, o2)], 10.0, 1, w.PRIOR_PX_S**2) - expected) / 10.0
    np.testing.assert_allclose(alpha, expected, rtol=1e-12)
    w.reset()
    np.testing.assert_array_equal(w.alpha, [1.0, 1.0])
    assert lead_ticks(0.08, 1 / 30) == 3 and lead_ticks(0.0, 1 / 30) == 1


def test_a_manoeuvre_excuses_the_predictions_in_flight_in_its_coordinates():
    w = FeedForwardWeight(2, 10.0)
    for _ in range(3):
        w.issue(np.array([100.0, 100.0]), 3)
    w.manoeuvre(np.array([True, False]))  # a reversal: the three predictions in flight missed it
    for _ in range(3):
        alpha = w.observe(np.array([-100.0, -100.0]))
        w.issue(np.array([-100.0, -100.0]), 3)
    assert alpha[0] == 1.0  # excused: nothing judged in coordinate 0 but the prior
    assert alpha[1] < 0.8  # judged: every one pointed the wrong way
    for _ in range(3):  # the predictions after the reversal are judged again
        alpha = w.observe(np.array([100.0, 100.0]))
        w.issue(np.array([100.0, 100.0]), 3)
    assert alpha[0] < 1.0


def test_ff_weigh_is_a_setting_of_ours_and_off_in_the_published_preset():
    assert ControllerConfig().ff_weigh is True
    assert CONTROLLER_PRESETS["published"]["ff_weigh"] is False
    with pytest.raises(ConfigError, match="ff_weigh"):
        ControllerConfig(ff_weigh=1)


def dev_run(mode: str, path: str, weigh: bool = True) -> float:
    """A short dev-like run (paths-dev.toml's base: paper plant, geometric, 1050 mm/s, the
    scene varied by a dev seed, reversals at 5 m/s^2), 6 s: its mean error [px]."""
    settings = {
        "plant": "paper",
        "vision": "geometric",
        "path": path,
        "speed": 1050,
        "seed": 101,
        "vary_scene": True,
        "world.amplitude_m": 0.25,
        "target_accel": 5,
        "duration": 6,
        "mode": mode,
        "controller.ff_weigh": weigh,
    }
    return Simulation(resolve(settings)).run().mean_error_px


def test_weighing_the_feed_forward_by_its_skill_beats_the_unweighed_one_on_the_eight():
    """Dev-like (paths-dev.toml's eight at 1050 mm/s, paper plant, seed 101, 6 s): the unweighed
    extrapolation overshoots the eight's turns, worse than none. Measured: mean error 27.8 px
    unweighed, 16.2 weighed, conventional AVS 30.4."""
    off, on = dev_run("extended", "eight", weigh=False), dev_run("extended", "eight")
    assert on < 0.8 * off and on < 0.8 * dev_run("conventional", "eight")
