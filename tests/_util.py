"""Small helpers shared by the demo tests."""

import socket
import time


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
