"""Render vision at the cost of the windows: the windowed path against the whole image, open-loop.

Under exposure and lens distortion render vision draws only what the trackers read: each search
window's sub-frames inside the pinhole rectangles the lens images onto it, their mean, and the
lens's remap restricted to the window (``SceneRenderer._exposed_windows``). Here states recorded
from closed-loop runs on the paper plant (the arm's joints at the exposure's sub-frames and the
target there: the views of both cameras, with the trackers as they were) are replayed through
both paths, the windowed one and today's whole image: the windows' grey levels agree within
1 grey level RMS (and by at most a few grey levels anywhere), the tracked positions within
0.05 px. The runs are seeded; the speeds span Table 1's 150-1200 mm/s.
"""

import copy

import numpy as np
import pytest

from avs_viz.config import RunConfig, plant_preset
from avs_viz.sim import Simulation
from avs_viz.world.camera import PinholeCamera
from avs_viz.world.markers import Marker
from avs_viz.world.render import SceneRenderer, _disjoint

SPEEDS = (150.0, 600.0, 1200.0)


def _recorded_states(speed_mm_s: float, ticks: int = 12, every: int = 2, **plant):
    """From a closed-loop paper-plant run at ``speed_mm_s`` (its settings changed by ``plant``):
    per recorded tick and camera, the views of the exposure's sub-frames, a copy of the camera's
    tracker, and the noise offset."""
    sim = Simulation(
        RunConfig(duration=3.0, settle_s=0.3, seed=3).with_(
            vision="render", speed_mm_s=speed_mm_s, **(plant_preset("paper") | plant)
        ),
        camera_thread=False,
    )
    sim.explore(400)
    v = sim.world.vision
    k1 = v.world.config.distortion_k1
    states = []
    rng = np.random.default_rng(7)
    for i in range(ticks * every):
        sim.tick()
        if i % every:
            continue
        markers, poses = v._scene()
        exposure = v._exposure_views(markers)
        views = exposure if exposure is not None else ([x] for x in v.renderer.views(poses, markers))
        for side, vs in zip((v.left, v.right), views):
            states.append((list(vs), copy.deepcopy(side), v.renderer.draw_noise(rng)))
    return v.renderer, k1, sim.world.image_size, states


@pytest.mark.parametrize("speed", SPEEDS)
def test_windowed_exposure_and_lens_equal_the_whole_image_on_recorded_states(speed):
    # the target hidden for a while: its lost ticks' wide searches are compared too
    r, k1, size, states = _recorded_states(speed, occlusions=(("target", 0, 0.2, 0.5),))
    sq, n_px, worst, d_uv, compared, with_lost = 0.0, 0, 0, [], 0, 0
    for views, tracker, offset in states:
        wins = tracker.windows(size)
        part = r.exposed(views, k1, offset, wins)  # the windowed path
        whole = r.exposed(views, k1, offset)  # today's whole image
        for x0, y0, x1, y1 in _disjoint(wins, *size):
            d = part[y0:y1, x0:x1].astype(float) - whole[y0:y1, x0:x1]
            sq += float((d * d).sum())
            n_px += d.size
            worst = max(worst, int(np.abs(d).max()))

        # the same tracker on each image (a lost feature's wide searches get their windows, a
        # whole-image search the whole image)
        def wider(windows=None, views=views, offset=offset, whole=whole):
            return whole if windows is None else r.exposed(views, k1, offset, windows)

        ta, tb = copy.deepcopy(tracker), copy.deepcopy(tracker)
        uv_a, ok_a = ta.track(part, wider)
        uv_b, ok_b = tb.track(whole)
        assert np.array_equal(ok_a, ok_b)
        d_uv.append(np.abs(uv_a[ok_a] - uv_b[ok_b]).max(initial=0.0))
        compared += int(ok_a.sum())
        with_lost += int(not ok_b.all())
    rms = np.sqrt(sq / n_px)
    print(
        f"{speed:g} mm/s: {len(states)} images ({with_lost} with a feature lost), RMS {rms:.4f} grey, "
        f"max {worst}, max |d uv| {max(d_uv):.4f} px"
    )
    assert compared > 5 * len(states) and with_lost > 0  # most features were found and compared
    assert rms <= 1.0 and worst <= 8
    assert max(d_uv) <= 0.05


@pytest.mark.parametrize("plant", [dict(distortion_k1=0.0), dict(exposure_s=0.0)], ids=["exposure only", "lens only"])
def test_each_factor_alone_is_windowed_the_same_way(plant):
    r, k1, size, states = _recorded_states(900.0, ticks=4, **plant)
    for views, tracker, offset in states:
        wins = tracker.windows(size)
        part, whole = r.exposed(views, k1, offset, wins), r.exposed(views, k1, offset)
        for x0, y0, x1, y1 in _disjoint(wins, *size):
            d = part[y0:y1, x0:x1].astype(float) - whole[y0:y1, x0:x1]
            assert np.sqrt((d * d).mean()) <= 1.0


def test_the_windowed_path_draws_nothing_outside_the_windows():
    """Outside the windows the image stays plain: the markers and the background are drawn
    only where the windows' pixels read them."""
    cam = PinholeCamera()
    r = SceneRenderer(cam, None, image_noise_gray=0.0, gray=True)
    near = Marker(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0]), 0.06, "target")
    far = Marker(np.array([0.3, 0.2, 1.0]), np.array([0.0, 0.0, -1.0]), 0.06, "landmark")
    views = [r.views([np.eye(4)], [near.moved_to(near.center + [0.002 * k, 0, 0]), far])[0] for k in range(4)]
    u, v = cam.project(np.eye(4), near.center[None])[0][0].round().astype(int)
    win = [(u - 31, v - 31, u + 32, v + 32)]
    part, whole = r.exposed(views, -0.05, None, win), r.exposed(views, -0.05)
    outside = np.ones(part.shape, bool)
    outside[v - 31 : v + 32, u - 31 : u + 32] = False
    assert (part[outside] == r.plain_color[0]).all()
    assert (whole[outside] != r.plain_color[0]).any()  # the far marker is in the whole image
    d = part[~outside].astype(int) - whole[~outside]
    assert np.abs(d).max() <= 1
