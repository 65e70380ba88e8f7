"""The viewer and the figure of a run without the constraint controller (no path, no macro tip):
the scene's marker follows the first recorded frame, and the PNG is written."""

from __future__ import annotations

import numpy as np
import pytest
from meshcat.path import Path as MeshcatPath
from micromacro.viz.scene import build_scene

import micromacro as mm
from micromacro.results.plots import plot_result
from micromacro.results.result import SimulationResult


@pytest.fixture(scope="module")
def free_result(tmp_path_factory):
    robot = mm.load_robot("models/micro_macro_4link.urdf", gravity=True)
    res = mm.simulate(robot, t_final=0.5, frames=["payload"], output_dt=0.01)
    return res.save(tmp_path_factory.mktemp("open") / "free.npz")


def test_the_scene_marks_the_recorded_frame(free_result):
    res = SimulationResult.load(free_result)
    scene = build_scene(free_result, magnify=1.0)
    assert not scene.has_reference
    path = scene.paths["macro_tip"]
    clip = scene.animation.clips[MeshcatPath(tuple(path.strip("/").split("/")))]
    values = np.asarray(clip.tracks["position"].values, dtype=float)
    times = scene.t0 + np.asarray(clip.tracks["position"].frames, dtype=float) / clip.fps * (
        scene.fps / scene.frames.fps
    )
    expected = np.column_stack([np.interp(times, res.t, c) for c in res.frames["payload"].T])
    assert np.abs(values - expected).max() < 1e-6  # the payload's world position (magnify = 1)


def test_the_figure_of_a_free_response(free_result, tmp_path):
    out = plot_result(SimulationResult.load(free_result), tmp_path / "free.png", title="free response")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
