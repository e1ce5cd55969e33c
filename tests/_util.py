"""Small helpers shared by the tests."""

import copy
import functools
import socket
import time

import numpy as np

from avs_viz.world.markers import Marker


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(pred, timeout: float = 5.0, step: float = 0.02):
    """Poll ``pred`` until it returns something truthy or ``timeout`` [s] passes; returns its last value."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = pred()
        if v:
            return v
        time.sleep(step)
    return pred()


def facing_marker(center, kind="landmark", index=0, size=0.1, tilt=(0.0, 0.0)) -> Marker:
    """A marker at ``center`` facing a camera at the origin looking along +z (tilted by ``tilt``)."""
    n = np.array([tilt[0], tilt[1], -1.0])
    return Marker(
        center=np.asarray(center, dtype=float),
        normal=n / np.linalg.norm(n),
        size=size,
        kind=kind,
        index=index,
        up=np.array([0.0, -1.0, 0.0]),
    )


def unbuildable(run):
    """``run`` with its world naming an arm that does not exist, set past the configuration's
    checks: building a Simulation of it raises ConfigError (an AVSError) in the World, as any
    set-up that cannot start does, here or in a child process (the config pickles as it is)."""
    world = copy.copy(run.world)
    object.__setattr__(world, "arm", "no-such-arm")
    out = copy.copy(run)
    object.__setattr__(out, "world", world)
    return out


@functools.cache
def _offscreen_gl_works() -> bool:
    import subprocess
    import sys

    code = (
        "from avs_viz.world.mujoco.gl import use_offscreen_gl; use_offscreen_gl(); import mujoco; "
        "m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><light/></worldbody></mujoco>'); "
        "mujoco.Renderer(m, 8, 8).close()"
    )
    return subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=60).returncode == 0


def skip_without_offscreen_gl() -> None:
    """Skip the calling test module when MuJoCo cannot render offscreen here (no Mesa EGL:
    ``apt-get install libegl1 libgl1-mesa-dri``, which ``.ci/run`` does), saying why, as the
    browser test does without Chromium; a renderer that works runs every test."""
    import pytest

    if not _offscreen_gl_works():
        pytest.skip(
            "MuJoCo cannot render offscreen here: apt-get install libegl1 libgl1-mesa-dri", allow_module_level=True
        )
