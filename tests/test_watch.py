"""`dronenav-mj watch` in a real browser: headless Chromium screenshots MuJoCo's web viewer."""

from __future__ import annotations

import shutil
import socket
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from dronenav_mj.watch import READY

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="needs headless Chromium (Debian: apt-get install chromium)"
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def screenshot(url: str, path: Path) -> np.ndarray:
    """A headless-Chromium screenshot of `url` (WebGL on SwiftShader), as an RGB array."""
    import imageio.v3 as iio

    cmd = [
        CHROMIUM,
        "--headless=new",
        "--no-sandbox",
        "--use-gl=angle",
        "--use-angle=swiftshader",
        "--enable-unsafe-swiftshader",
        "--virtual-time-budget=15000",
        "--window-size=800,600",
        f"--screenshot={path}",
        url,
    ]
    subprocess.run(cmd, capture_output=True, check=True)
    return iio.imread(path)[..., :3].astype(int)


def test_watch_streams_the_flight_to_a_browser(tmp_path: Path) -> None:
    pytest.importorskip("mujoco.studio.launch_web", reason="needs mujoco >= 4")
    port = _free_port()
    cmd = [sys.executable, "-m", "dronenav_mj", "watch", "--policy", "astar"]
    cmd += ["--map", "physics5", "--port", str(port), "--replays", "100"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ready, lines = threading.Event(), []

    def drain() -> None:  # read all output, or the viewer blocks on a full pipe
        for line in proc.stdout:
            lines.append(line)
            if READY in line:
                ready.set()
        ready.set()

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        ready.wait()  # the scene is served: an event, not a guessed time
        assert proc.poll() is None, "".join(lines[-20:])
        # under load the WebAssembly viewer may start after Chromium's virtual-time budget ran
        # out (a black page): look again, a bounded number of times
        for attempt in range(4):
            img = screenshot(f"http://localhost:{port}/", tmp_path / f"watch{attempt}.png")
            if img.std() > 20:
                break
    finally:
        proc.terminate()
        proc.wait()
        reader.join()
    assert img.shape[:2] == (600, 800)
    assert img.std() > 20 and len(np.unique(img.reshape(-1, 3), axis=0)) > 1000  # not blank
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    floor = (b > r + 15) & (b > 90)  # the blue-grey checker floor
    pillars = (r > b + 20) & (r >= g) & (r > 60)  # the brown pillars of physics5
    goal = (g > r + 40) & (g > b + 20)  # the green goal pad
    assert floor.mean() > 0.2, floor.mean()
    assert pillars.mean() > 0.01, pillars.mean()
    assert goal.mean() > 0.0005, goal.mean()
