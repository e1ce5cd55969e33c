"""Small helpers shared by the tests."""

import copy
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
