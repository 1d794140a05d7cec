"""`magbench gui --sim` on a real X server (Xvfb, Qt's xcb platform), as a new user starts it.

Every other GUI test runs offscreen, which needs none of the xcb libraries: this one
catches a machine where the window cannot open on a desktop at all ("Could not load the
Qt platform plugin xcb"). It screenshots the real X screen with ImageMagick's `import`
and closes the GUI with SIGTERM, as a session manager would.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SCREEN = (1600, 1000)
LAMP_ON = (0x2E, 0x9D, 0x3A)  # app/gui/status_lights.py "on": the turntable is connected
START_TIMEOUT_S = 90.0
CLOSE_TIMEOUT_S = 30.0


def _tool(name: str) -> str:
    path = shutil.which(name)
    assert path, f"{name} not found: run scripts/system-deps.sh (as root) first"
    return path


def _start_xvfb(log: Path) -> tuple[subprocess.Popen[bytes], str]:
    """Xvfb on a display it picks itself (-displayfd), so parallel runs never collide."""
    read_fd, write_fd = os.pipe()
    with log.open("wb") as err:
        xvfb = subprocess.Popen(
            [_tool("Xvfb"), "-displayfd", str(write_fd), "-screen", "0",
             f"{SCREEN[0]}x{SCREEN[1]}x24", "-nolisten", "tcp"],
            pass_fds=(write_fd,), stdout=subprocess.DEVNULL, stderr=err)
    os.close(write_fd)
    with os.fdopen(read_fd, "rb") as r:
        number = r.readline().strip().decode()
    assert number.isdigit(), f"Xvfb did not start: {log.read_text(errors='replace')}"
    return xvfb, f":{number}"


def _screenshot(display: str, png: Path | None = None) -> np.ndarray:
    """The whole X screen as an (h, w, 3) uint8 array (and a PNG for a person, if asked)."""
    out = subprocess.run(
        [_tool("import"), "-display", display, "-window", "root", "-depth", "8", "ppm:-"],
        capture_output=True, check=True, timeout=30).stdout
    m = re.match(rb"P6\s+(\d+)\s+(\d+)\s+(\d+)\s", out)
    assert m, f"import wrote no PPM ({out[:40]!r})"
    w, h, maxval = (int(g) for g in m.groups())
    assert maxval == 255
    img = np.frombuffer(out[m.end():m.end() + w * h * 3], dtype=np.uint8).reshape(h, w, 3)
    if png is not None:
        subprocess.run([_tool("import"), "-display", display, "-window", "root", str(png)],
                       check=True, timeout=30)
    return img


def _window_box(img: np.ndarray, background: np.ndarray) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1) of everything not the empty screen's colour."""
    drawn = np.any(img != background, axis=2)
    ys, xs = np.nonzero(drawn)
    if xs.size == 0:
        return None
    return int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1


def _connected_lamp(img: np.ndarray) -> bool:
    """The green 'connected' lamp is on screen (the window drew the simulators' state)."""
    return int(np.all(img == LAMP_ON, axis=2).sum()) >= 50  # a 14 px lamp: ~150 pixels


@pytest.mark.slow
def test_gui_opens_a_real_window_under_x11_and_closes_on_sigterm(tmp_path: Path) -> None:
    xvfb, display = _start_xvfb(tmp_path / "xvfb.log")
    gui = None
    try:
        empty = _screenshot(display)
        assert len(np.unique(empty.reshape(-1, 3), axis=0)) == 1  # nothing drawn yet
        env = {**os.environ, "DISPLAY": display, "QT_QPA_PLATFORM": "xcb"}
        env.pop("WAYLAND_DISPLAY", None)
        log = (tmp_path / "gui.out").open("wb")
        gui = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "gui", "--sim", "--db",
             str(tmp_path / "sessions.sqlite")],
            cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + START_TIMEOUT_S
        img = empty
        while time.monotonic() < deadline:
            if gui.poll() is not None:
                break
            img = _screenshot(display)
            box = _window_box(img, empty[0, 0])
            if box and box[2] - box[0] >= 1000 and box[3] - box[1] >= 700 and \
                    _connected_lamp(img):
                break
            time.sleep(0.5)
        output = (tmp_path / "gui.out").read_text(errors="replace")
        assert gui.poll() is None, f"the GUI exited ({gui.returncode}): {output[-2000:]}"
        box = _window_box(img, empty[0, 0])
        assert box is not None, "nothing was drawn on the X screen"
        x0, y0, x1, y1 = box
        # the main window asks for 1400x900; a window manager-less Xvfb shows it whole
        assert x1 - x0 >= 1000 and y1 - y0 >= 700, f"window region {box}"
        assert _connected_lamp(img), "the turntable's 'connected' lamp never lit"
        colours = len(np.unique(img[y0:y1, x0:x1].reshape(-1, 3), axis=0))
        assert colours >= 100, f"only {colours} colours in the window: blank or unpainted"
        _screenshot(display, tmp_path / "gui-x11.png")  # kept with the test's files

        gui.send_signal(signal.SIGTERM)
        rc = gui.wait(CLOSE_TIMEOUT_S)
        output = (tmp_path / "gui.out").read_text(errors="replace")
        assert rc == 0, f"exit {rc}: {output[-2000:]}"
        assert "Traceback" not in output, output[-2000:]
        assert _window_box(_screenshot(display), empty[0, 0]) is None  # the window is gone
    finally:
        if gui is not None and gui.poll() is None:
            gui.kill()
            gui.wait(10)
        xvfb.terminate()
        xvfb.wait(10)
