"""The exported viewer in a real browser (headless Chromium, Debian's ``chromium``): the robot
is drawn where the model puts it and the animation plays.

Chromium's virtual time (``--virtual-time-budget``) makes the page's clock, and so the
animation, advance by a fixed amount before the screenshot; WebGL runs on SwiftShader (no GPU).
Without Chromium the test is skipped, except on CI (``CI=true``), where it fails.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest
from micromacro.viz import build_scene, export_html
from PIL import Image

from micromacro.results.result import SimulationResult
from micromacro.simulation.integrate import simulate
from micromacro.studies.scenarios import Scenario

WINDOW = (1000, 640)
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
    "--enable-unsafe-swiftshader",  # software WebGL, opted in explicitly (Chromium >= 130 asks)
    "--hide-scrollbars",
    f"--window-size={WINDOW[0]},{WINDOW[1]}",
]


@pytest.fixture(scope="module")
def chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        if os.environ.get("CI") == "true":
            pytest.fail("chromium is not installed (Debian package 'chromium'; .ci/run installs it)")
        pytest.skip("chromium is not installed")
    return exe


def screenshot(chromium: str, page: Path, out: Path, budget_ms: int) -> np.ndarray:
    """The page after ``budget_ms`` of virtual time, as an (H, W, 3) array."""
    with tempfile.TemporaryDirectory(prefix="chromium-") as profile:
        proc = subprocess.run(
            [
                chromium,
                *FLAGS,
                f"--user-data-dir={profile}",
                f"--screenshot={out}",
                f"--virtual-time-budget={budget_ms}",
                page.resolve().as_uri(),
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert out.is_file(), f"chromium wrote no screenshot (exit {proc.returncode}): {proc.stderr[-2000:]}"
    return np.asarray(Image.open(out).convert("RGB"), dtype=float)


def project(scene, points: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Pixel coordinates (x right, y down) of model-frame points: meshcat's perspective camera
    at ``scene.camera`` looking at the viewer's origin, z up, ``scene.fov`` vertical."""
    w, h = size
    eye = np.asarray(scene.camera, dtype=float)
    fwd = -eye / np.linalg.norm(eye)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    rel = points + scene.offset - eye
    depth = rel @ fwd
    t = np.tan(np.radians(scene.fov) / 2)
    x = (rel @ right) / (depth * t * (w / h))
    y = (rel @ up) / (depth * t)
    return np.column_stack([(x + 1) / 2 * w, (1 - y) / 2 * h])


def robot_pixels(img: np.ndarray, px: np.ndarray, radius: int = 4) -> np.ndarray:
    """For each pixel position: is a pixel within ``radius`` far from the background (each row's
    median colour: the background is a vertical gradient)? The robot's links are drawn opaque
    and much darker or more saturated than the light background; the translucent ghost is not."""
    bg = np.median(img, axis=1)
    far = np.linalg.norm(img - bg[:, None, :], axis=2) > 80.0
    h, w = far.shape
    hits = []
    for x, y in np.round(px).astype(int):
        x0, x1, y0, y1 = max(x - radius, 0), min(x + radius + 1, w), max(y - radius, 0), min(y + radius + 1, h)
        hits.append(x0 < x1 and y0 < y1 and bool(far[y0:y1, x0:x1].any()))
    return np.array(hits)


@pytest.mark.slow
def test_exported_page_draws_and_plays(chromium, tmp_path):
    """Export a 2 s run, screenshot it at two times: at each, the robot's links are drawn
    where the model puts them at about that time, and the two screenshots differ."""
    plant, _, controller = Scenario.load("fig3a").build()
    result = simulate(plant, controller, t_final=2.0)
    path = result.save(tmp_path / "short.npz")
    scene = build_scene(path, magnify=1.0)
    page = export_html(scene, tmp_path / "short.html")

    res = SimulationResult.load(path)
    links = [f"link{i}__seg{j}" for i in (1, 2) for j in range(8)] + ["link3", "link4", "payload"]
    budgets = (600, 1600)
    shots, best = [], []
    for budget in budgets:
        img = screenshot(chromium, page, tmp_path / f"shot{budget}.png", budget)
        assert img.shape[:2] == (WINDOW[1], WINDOW[0])
        # the arm at the frames around the page's time (loading takes a little of the budget)
        t = budget / 1000.0
        candidates = [i for i, ti in enumerate(res.t) if t - 0.5 <= ti <= t + 0.05]
        scores = []
        for i in candidates:
            centres = np.array([_link_point(plant, res.q[i], link) for link in links])
            scores.append(robot_pixels(img, project(scene, centres, (img.shape[1], img.shape[0]))).mean())
        k = int(np.argmax(scores))
        assert scores[k] >= 0.9, f"robot not drawn where expected at t ~ {t} s (best match {scores[k]:.2f})"
        shots.append(img)
        best.append(res.t[candidates[k]])
    assert best[1] - best[0] > 0.5  # the matched times advance with the clock
    changed = np.linalg.norm(shots[1] - shots[0], axis=2) > 30.0
    assert changed.sum() > 2000, "the two screenshots are (nearly) identical: the animation does not play"


def _link_point(robot, q: np.ndarray, link: str) -> np.ndarray:
    """A point on the link's visual: the middle of a beam segment, or the link's own origin
    shifted to its box centre for the micro links."""
    m = robot.frame_placement(q, link)
    if link.startswith("link") and "__seg" in link:
        return m.act(np.array([0.0625, 0.0, 0.0]))
    if link in ("link3", "link4"):
        return m.act(np.array([0.125, 0.0, 0.0]))
    return m.translation
