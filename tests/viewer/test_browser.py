"""``manway view`` in a real browser: the command serves a recorded 1 s trot, headless
Chromium (software WebGL) opens it, the robot shows, the timeline moves it, the server stops."""

from __future__ import annotations

import os
import select
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from .browser import Browser, chromium_binary

#: A pixel differs when a channel differs by more than this (0-255).
_PIXEL_DIFF = 40
#: The robot covers more pixels than this in a 1280 x 800 window (measured: 38,000; moving the
#: timeline to its end changes 54,000 left of the control panel).
_ROBOT_PIXELS = 2000
#: Let the software renderer draw a frame or two after the scene changes, s.
_SETTLE_S = 3.0
#: The client fades the scene in when it first loads, s (measured: done within 6 s).
_FADE_IN_S = 8.0


def _changed(a: np.ndarray, b: np.ndarray, width: int | None = None) -> int:
    """Pixels that differ between two screenshots (left ``width`` columns only, if given)."""
    if width is not None:
        a, b = a[:, :width], b[:, :width]
    return int(np.sum(np.max(np.abs(a.astype(int) - b.astype(int)), axis=2) > _PIXEL_DIFF))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _serve(directory, port):
    """``manway view DIR --port P``, started; returns the process and the URL it printed."""
    process = subprocess.Popen(
        [sys.executable, "-m", "manway.cli", "view", str(directory), "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    deadline = time.monotonic() + 120
    assert process.stdout is not None
    while time.monotonic() < deadline:
        ready, _, _ = select.select([process.stdout], [], [], 1.0)
        if ready:
            line = process.stdout.readline()
            if line.startswith("manway view: "):
                return process, line.split()[2].replace("localhost", "127.0.0.1")
            if not line and process.poll() is not None:
                break
    process.kill()
    pytest.fail(f"manway view did not start (exit code {process.poll()})")


@pytest.mark.slow
def test_the_viewer_shows_the_robot_and_the_timeline_moves_it(walk_run, tmp_path):
    binary = chromium_binary()
    if binary is None:
        pytest.skip("no chromium binary on PATH (.ci/run installs Debian's chromium)")
    process, url = _serve(walk_run.directory, _free_port())
    browser = None
    try:
        browser = Browser(binary)
        browser.open(url)
        browser.wait_for_text("t = 0.00 s")  # the control panel's caption: frame 0 arrived
        time.sleep(_FADE_IN_S)
        first = browser.screenshot(tmp_path / "first.png")
        # The same view with the robot hidden is the empty scene.
        assert browser.click_checkbox("robot")
        time.sleep(_SETTLE_S)
        empty = browser.screenshot(tmp_path / "empty.png")
        assert _changed(first, empty) > _ROBOT_PIXELS
        assert browser.click_checkbox("robot")
        # The timeline's End key: the last frame, the robot 0.3 m further on.
        last = f"t = {walk_run.log.arrays()['t_s'][-1]:.2f} s"
        browser.press_on("[role=slider]", "End", 35)
        browser.wait_for_text(last)
        time.sleep(_SETTLE_S)
        moved = browser.screenshot(tmp_path / "moved.png")
        # Compared left of the control panel: the scene itself changed, not only the text.
        assert _changed(first, moved, width=900) > _ROBOT_PIXELS
    finally:
        if browser is not None:
            browser.close()
        process.send_signal(signal.SIGINT)
        try:
            code = process.wait(20)
        except subprocess.TimeoutExpired:
            process.kill()
            raise
    assert code == 0
