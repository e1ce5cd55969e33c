"""The live demo in the MuJoCo world, without a browser.

A ``--world mujoco`` demo builds its scene (the arm at MuJoCo's joints, the frustums at
MuJoCo's camera poses, the marks and the target) and ticks; its camera panels show MuJoCo's
own images; every MuJoCo render happens on the control thread, which built the renderer
(a MuJoCo GL context belongs to one thread); the World dropdown rebuilds the run in the
other world as Reset does.
"""

import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from _util import skip_without_offscreen_gl

import avs_viz.world.mujoco  # noqa: F401  (picks the offscreen GL backend before MuJoCo is imported)

mujoco = pytest.importorskip("mujoco")
skip_without_offscreen_gl()

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from _util import free_port, wait_until  # noqa: E402
from test_viz import _pose, _world_pose  # noqa: E402

from avs_viz.config import RunConfig  # noqa: E402
from avs_viz.viz.app import DemoApp  # noqa: E402
from avs_viz.viz.scene import arm_link_meshes  # noqa: E402
from avs_viz.world.mujoco.run_world import MujocoRunWorld  # noqa: E402


@pytest.fixture
def gl_threads(monkeypatch):
    """The names of the threads that made and used MuJoCo renderers (while the fixture lives)."""
    seen = {"made": [], "render": []}
    init, render = mujoco.Renderer.__init__, mujoco.Renderer.render

    def made(self, *a, **k):
        seen["made"].append(threading.current_thread().name)
        init(self, *a, **k)

    def rendered(self, *a, **k):
        seen["render"].append(threading.current_thread().name)
        return render(self, *a, **k)

    monkeypatch.setattr(mujoco.Renderer, "__init__", made)
    monkeypatch.setattr(mujoco.Renderer, "render", rendered)
    return seen


def test_a_mujoco_demo_draws_mujocos_arm_and_images_and_renders_on_the_control_thread(gl_threads):
    a = DemoApp(RunConfig().with_(engine="mujoco"), port=free_port(), light=True).start()
    try:
        assert isinstance(a.sim.world, MujocoRunWorld)
        assert wait_until(lambda: a.stats()["ticks"] >= 3, timeout=60)
        a.request("run", on=False)
        assert wait_until(lambda: not a.applied_settings()["running"])
        time.sleep(0.2)  # the tick in flight, if any, has finished
        w = a.sim.world.truth
        # every drawn link is where MuJoCo's body of that name is (xpos, xmat) at MuJoCo's joints
        arm, drawn = a.scene.arm, w.drawing_arm
        model = drawn.model
        checked = 0
        for link in arm_link_meshes(drawn.name, True):
            if not model.existFrame(link):
                continue
            fr = model.frames[model.getFrameId(link)]
            T_drawn = _world_pose(arm, model.names[int(fr.parentJoint)]) @ fr.placement.homogeneous
            b = w.model.body(link).id
            np.testing.assert_allclose(T_drawn[:3, 3], w.data.xpos[b], atol=1e-6)
            np.testing.assert_allclose(T_drawn[:3, :3], w.data.xmat[b].reshape(3, 3), atol=1e-6)
            checked += 1
        assert checked >= 8
        # the frustums at MuJoCo's camera poses, the target where MuJoCo's target is
        T_joint = _world_pose(arm, arm.joint_frame_of(drawn, drawn.spec.flange))
        for frustum, T_cam in zip(a.scene.frustums, w.camera_poses()):
            np.testing.assert_allclose(T_joint @ _pose(frustum), T_cam, atol=1e-6)
        np.testing.assert_allclose(a.scene.target.position, w.data.mocap_pos[w.scene.target_mocap], atol=1e-6)
        # the camera panels show MuJoCo's images (the ones the tracker saw), with the overlays
        frame = a.images.snapshot(a.sim, a.last_rec)
        assert frame.images is not None
        left, _ = a.images.draw(frame)
        shown = cv2.resize(frame.images[0], a.images.size, interpolation=cv2.INTER_AREA)
        assert np.median(np.abs(left[..., 0].astype(int) - shown)) <= 1  # MuJoCo's pixels, a few overlays
        # a reset rebuilds MuJoCo's world on the control thread too
        a.request("reset")
        a.request("run", on=True)
        n = a.stats()["ticks"]
        assert wait_until(lambda: a.stats()["ticks"] >= n + 3, timeout=60)
        assert a.stats()["fault"] is None
    finally:
        a.stop()
    assert gl_threads["made"] and gl_threads["render"]
    assert set(gl_threads["made"]) == {"avs-viz-control"}
    assert set(gl_threads["render"]) == {"avs-viz-control"}


def test_the_world_dropdown_rebuilds_the_run_in_the_other_world(gl_threads):
    a = DemoApp(RunConfig().with_(vision="geometric"), port=free_port(), light=True, compare_in_process=True)
    a.start()
    try:
        assert a.gui_handles["world"].value == "kinematic"
        a.gui_handles["world"].value = "mujoco"  # as the browser does: the callback queues it
        assert wait_until(lambda: a.applied_settings()["engine"] == "mujoco", timeout=60)
        assert isinstance(a.sim.world, MujocoRunWorld)
        n = a.stats()["ticks"]
        assert wait_until(lambda: a.stats()["ticks"] >= n + 3, timeout=60)
        a.request("compare", mode="conventional")  # in this process: both MuJoCo runs on the control thread
        assert wait_until(lambda: a.applied_settings()["compare"], timeout=60)
        n = a.stats()["ticks"]
        assert wait_until(lambda: a.stats()["ticks"] >= n + 3, timeout=60)
        assert isinstance(a.sim2.world, MujocoRunWorld)
        a.request("world", engine="kinematic")
        assert wait_until(lambda: a.applied_settings()["engine"] == "kinematic", timeout=60)
        assert wait_until(lambda: a.gui_handles["world"].value == "kinematic")
        assert a.stats()["fault"] is None
    finally:
        a.stop()
    assert set(gl_threads["made"]) <= {"avs-viz-control"}  # geometric vision in MuJoCo renders nothing
