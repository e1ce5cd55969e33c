"""The demo's scene thread (``viz.app.LatestWorker``): the newest state wins, nothing is
drawn out of order, and an error in the drawing reaches the control thread."""

from __future__ import annotations

import threading

import pytest

from avs_viz.viz.app import LatestWorker


def test_a_post_while_drawing_replaces_the_waiting_one_and_order_is_kept():
    drawn, gate, started = [], threading.Event(), threading.Event()

    def draw(item):
        if item == 0:
            started.set()
            assert gate.wait(5.0)
        drawn.append(item)

    w = LatestWorker(draw, name="test-latest")
    try:
        w.post(0)
        assert started.wait(5.0)  # 0 is being drawn
        for i in range(1, 6):  # each replaces the one before it while 0 is drawn
            w.post(i)
        gate.set()
        w.wait_idle()
        assert drawn == [0, 5]
        w.post(6)
        w.wait_idle()
        assert drawn == [0, 5, 6]
    finally:
        w.close()


def test_an_error_in_the_drawing_is_raised_on_the_posting_thread_once():
    def draw(item):
        if item == "bad":
            raise RuntimeError("scene drawing failed")

    w = LatestWorker(draw, name="test-latest")
    try:
        w.post("bad")
        with pytest.raises(RuntimeError, match="scene drawing failed"):
            w.wait_idle()
        w.post("good")  # the worker goes on; the error was handed over once
        w.wait_idle()
    finally:
        w.close()


def test_close_ends_the_thread_even_with_an_item_waiting():
    gate = threading.Event()
    w = LatestWorker(lambda item: gate.wait(5.0), name="test-latest")
    w.post(1)
    w.post(2)
    gate.set()
    w.close()
    assert not w._thread.is_alive()


def test_a_replaced_frame_keeps_the_updates_the_newer_one_leaves_out():
    import numpy as np

    from avs_viz.viz.scene import SceneFrame

    q = np.zeros(7)
    older = SceneFrame(q=q, q2=np.ones(7), target=np.zeros(3), trail=np.zeros((4, 3)), cams=None, lost=False)
    newer = SceneFrame(q=q + 1, q2=None, target=np.ones(3), trail=None, cams=np.zeros((2, 3)), lost=True)
    m = SceneFrame.after(older, newer)
    assert m.q2 is older.q2 and m.trail is older.trail  # kept
    assert m.q is newer.q and m.target is newer.target and m.cams is newer.cams and m.lost  # the newer state

    drawn, gate, started = [], threading.Event(), threading.Event()

    def draw(item):
        if item == "busy":
            started.set()
            assert gate.wait(5.0)
        drawn.append(item)

    w = LatestWorker(draw, name="test-latest", merge=lambda a, b: f"{a}+{b}")
    try:
        w.post("busy")
        assert started.wait(5.0)
        w.post("a")
        w.post("b")  # merged with the waiting "a"
        gate.set()
        w.wait_idle()
        assert drawn == ["busy", "a+b"]
    finally:
        w.close()


def test_an_error_left_at_close_is_printed(capsys):
    w = LatestWorker(lambda item: 1 / 0, name="test-latest")
    w.post(1)
    import time

    for _ in range(200):  # until the drawing has failed
        if w._error is not None:
            break
        time.sleep(0.01)
    w.close()
    assert "ZeroDivisionError" in capsys.readouterr().err
