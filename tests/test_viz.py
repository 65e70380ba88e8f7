"""The viewer (issue 4) without a browser: what the animation's frames put where, the deflection
magnification, the exported page, the served viewer, and the one-line errors."""

from __future__ import annotations

import copy
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from conftest import cantilever_urdf
from meshcat.commands import SetAnimation, SetTransform
from meshcat.path import Path as MeshcatPath
from micromacro.viz import (
    RobotModelError,
    ViewerError,
    arm_length,
    automatic_magnification,
    build_scene,
    export_html,
    view_result,
)
from micromacro.viz.robots import link_visuals, plant_robot, slice_flexible

from micromacro import cli
from micromacro.exceptions import MicromacroError, ResultFileError
from micromacro.model.robot import FlexibleRobot
from micromacro.results.result import SimulationResult
from micromacro.simulation.integrate import simulate
from micromacro.studies.scenarios import Scenario


@pytest.fixture(scope="module")
def short_result(tmp_path_factory) -> Path:
    """fig3a for 2 s (the motion's first 2 s at w = 0.5 pi), saved as .npz + .json."""
    plant, _, controller = Scenario.load("fig3a").build()
    result = simulate(plant, controller, t_final=2.0)
    return result.save(tmp_path_factory.mktemp("viz") / "short.npz")


@pytest.fixture(scope="module")
def scene(short_result):
    return build_scene(short_result, magnify=1.0)


def _track(scene, path: str, prop: str) -> tuple[np.ndarray, np.ndarray]:
    """(result times, values) of one animation track of the node at ``path``."""
    clip = scene.animation.clips[MeshcatPath(tuple(path.strip("/").split("/")))]
    track = clip.tracks[prop]
    times = scene.t0 + np.asarray(track.frames, dtype=float) / clip.fps * (scene.fps / scene.frames.fps)
    return times, np.asarray(track.values, dtype=float)


def test_end_effector_frames_follow_the_result(short_result, scene):
    """With magnify = 1, the end-effector node's translation at every animation frame is the
    result's end-effector position at that frame's time (within 1e-9 m), the frames play in
    real time, and /meshcat only translates (so node coordinates are the model's world frame)."""
    res = SimulationResult.load(short_result)
    times, pos = _track(scene, scene.paths["end_effector"], "position")
    assert len(times) >= 0.9 * 30 * (res.t[-1] - res.t[0])  # about 30 frames per second of motion
    expected = np.column_stack([np.interp(times, res.t, c) for c in res.ee.T])
    assert np.max(np.linalg.norm(pos - expected, axis=1)) < 1e-9
    # real time: clip frame k plays at k / fps seconds, the result time t0 + k / fps
    clip = scene.animation.clips[MeshcatPath(tuple(scene.paths["end_effector"].strip("/").split("/")))]
    assert clip.fps == pytest.approx(1.0 / (res.t[1] - res.t[0]) / 3)  # every 3rd 100 Hz sample
    assert scene.duration == pytest.approx(times[-1] - times[0])
    root = [c for c in scene.commands if isinstance(c, SetTransform) and c.path.lower() == "/meshcat"]
    assert len(root) == 1
    np.testing.assert_allclose(root[0].matrix[:3, :3], np.eye(3))
    np.testing.assert_allclose(root[0].matrix[:3, 3], scene.offset)


def test_uneven_samples_are_interpolated(short_result, tmp_path):
    """A result with uneven sample times is resampled: coordinates interpolated onto a uniform
    30 fps grid; the end-effector node is then the forward kinematics of the interpolated
    coordinates, within the interpolation error of the result's own end-effector path."""
    res = SimulationResult.load(short_result)
    keep = np.sort(np.concatenate([np.arange(0, len(res.t), 2), [1, 7, 33]]))
    for name in ("t", "q", "v", "U", "C", "delta", "ddelta", "ee", "desired", "macro_tip", "macro_tip_rigid"):
        setattr(res, name, getattr(res, name)[keep])
    for name in ("reference_macro_tip", "mtilde_sigma_min", "mtilde_cond", "reach_fraction"):
        if hasattr(res, name):
            setattr(res, name, getattr(res, name)[keep])
    sc = build_scene(res, magnify=1.0, reference=False)
    assert sc.frames.indices is None and sc.fps == 30.0
    times, pos = _track(sc, sc.paths["end_effector"], "position")
    np.testing.assert_allclose(np.diff(times), 1 / 30.0, atol=1e-12)
    expected = np.column_stack([np.interp(times, res.t, c) for c in res.ee.T])
    assert np.max(np.linalg.norm(pos - expected, axis=1)) < 1e-3


def test_segments_are_placed_by_the_expanded_model(short_result):
    """The flexible links are drawn as the model deforms them: each segment node sits at
    Pinocchio's forward kinematics of the expanded model at P q_draw, q_draw the result's
    coordinates with the elastic ones multiplied by the magnification factor."""
    res = SimulationResult.load(short_result)
    plant = plant_robot(res)
    k = 7.0
    sc = build_scene(short_result, magnify=k, reference=False)
    times, pos = _track(sc, f"{sc.paths['robot']}/link2__seg5", "position")
    _, quat = _track(sc, f"{sc.paths['robot']}/link2__seg5", "quaternion")
    for i in (0, len(times) // 2, len(times) - 1):
        j = int(np.argmin(abs(res.t - times[i])))
        q = res.q[j].copy()
        q[plant.n_rigid :] *= k
        m = plant.frame_placement(q, "link2__seg5")
        np.testing.assert_allclose(pos[i], m.translation, atol=1e-12)
        x, y, z, w = quat[i]
        np.testing.assert_allclose(abs(np.dot([w, x, y, z], _quat_wxyz(m.rotation))), 1.0, atol=1e-12)
    # the drawn macro tip deviates from its rigid-link position k times as much (to first order)
    _, tip = _track(sc, sc.paths["macro_tip"], "position")
    i = int(np.argmax(res.macro_deviation[::3][: len(tip)]))
    j = int(np.argmin(abs(res.t - times[i])))
    drawn = np.linalg.norm(tip[i] - res.macro_tip_rigid[j])
    assert drawn == pytest.approx(k * res.macro_deviation[j], rel=0.15)


def _quat_wxyz(r: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(r).as_quat()
    return np.array([w, x, y, z])


def test_automatic_magnification(short_result):
    """The automatic factor draws the peak macro-tip deviation as ~10 % of the arm length
    (rounded down to 1-2-5), never below 1."""
    res = SimulationResult.load(short_result)
    plant = plant_robot(res)
    assert arm_length(plant) == pytest.approx(2.5, abs=1e-12)  # 1 + 1 + 0.25 + 0.25 m
    # this run deviates by ~0.22 m = 9 % of the arm already: factor 1
    assert automatic_magnification(res, plant) == 1.0
    small = copy.copy(res)
    small.macro_tip = res.macro_tip_rigid + np.array([1e-3, 0.0, 0.0])  # 1 mm peak
    assert automatic_magnification(small, plant) == 200.0  # 0.25 m / 1 mm = 250 -> 200
    rigid = copy.copy(res)
    rigid.macro_tip = res.macro_tip_rigid.copy()
    assert automatic_magnification(rigid, plant) == 1.0


def test_scene_contents(scene, short_result):
    """The scene holds the robot's visuals (beam slices, motors, payload), the ghost of the rigid
    reference (re-solved, matching the saved reference), the desired path, both trails, the
    label; the animation autoplays in a loop."""
    assert scene.warnings == []
    assert scene.has_reference
    paths = {c.path.lower() for c in scene.commands if hasattr(c, "path") and hasattr(c, "object")}
    robot = scene.paths["robot"]
    for link in ("base", "link1__seg0", "link1__seg7", "link2__seg3", "link3", "link4", "motor2", "payload"):
        assert any(p.startswith(f"{robot}/{link}/") for p in paths), link
    assert any(p.startswith(f"{scene.paths['reference']}/link1/") for p in paths)
    assert "/meshcat/paths/desired" in paths and "/meshcat/label" in paths
    for trail in ("end_effector", "macro_tip"):
        pieces = [p for p in paths if p.startswith(f"/meshcat/paths/{trail}/")]
        assert len(pieces) > 5
        _, vis = _track(scene, pieces[-1], "visible")
        assert not vis[0] and vis[-1]  # hidden until the motion reaches it
    anim = scene.commands[-1]
    assert isinstance(anim, SetAnimation) and anim.play and anim.repetitions == float("inf")
    html = scene.html()
    assert "deflection \u00d71" in html and "MeshCat.Viewer" in html


def test_export_html_is_self_contained(scene, tmp_path):
    """One file, no external resource, written atomically (no temporary file left)."""
    out = export_html(scene, tmp_path / "sub" / "view.html")
    text = out.read_text()
    assert out.stat().st_size < 4_000_000
    assert not re.search(r"<(script|link|img)[^>]+(src|href)=", text)
    assert text.count("handle_command_bytearray") >= len(scene.commands)
    assert [p.name for p in out.parent.iterdir()] == ["view.html"]


def test_flexible_link_visuals_bend_with_the_segments(write_urdf):
    """A visual left on a flexible link's root (here a cylinder along the beam: expand slices
    only boxes) is cut into one piece per segment, so that it bends as the segments move."""
    text = cantilever_urdf(length=1.0, segments=4).replace(
        '</link>\n  <joint name="tip_frame_mount"',
        '<visual><origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/>'
        '<geometry><cylinder radius="0.02" length="1.0"/></geometry></visual>'
        '</link>\n  <joint name="tip_frame_mount"',
    )
    path = write_urdf(text)
    from micromacro.model.robot import load_robot

    robot: FlexibleRobot = load_robot(path)
    visuals = slice_flexible(robot, link_visuals(robot.expanded_tree(), str(path), []))
    links = {v.link for v in visuals}
    assert {f"beam__seg{j}" for j in range(4)} <= links
    # every piece, placed by its segment at rest, lies in its quarter of the beam
    q0 = robot.neutral()
    for v in visuals:
        if v.link.startswith("beam__seg"):
            j = int(v.link[-1])
            m = robot.frame_placement(q0, v.link).homogeneous
            verts = v.mesh()[0] @ m[:3, :3].T + m[:3, 3]
            assert verts[:, 0].min() >= 0.25 * j - 0.02 and verts[:, 0].max() <= 0.25 * (j + 1) + 0.02


def test_missing_mesh_is_skipped_with_a_warning(write_urdf):
    text = cantilever_urdf(flexible=False).replace(
        '<link name="base"/>',
        '<link name="base"><visual><geometry><mesh filename="package://nowhere/base.stl"/></geometry>'
        '</visual><visual><geometry><mesh filename="base.stl"/></geometry></visual></link>',
    )
    path = write_urdf(text)
    import trimesh

    trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(path.parent / "base.stl")
    from micromacro.model.urdf import parse_urdf

    warnings: list[str] = []
    visuals = link_visuals(parse_urdf(str(path)), str(path), warnings)
    assert [v.kind for v in visuals] == ["mesh"] and visuals[0].path == path.parent / "base.stl"
    assert len(warnings) == 1 and "package://nowhere/base.stl" in warnings[0] and "\n" not in warnings[0]


# ------------------------------------------------------------------------------ errors
def _one_line(e: BaseException) -> str:
    msg = str(e)
    assert msg and "\n" not in msg
    return msg


def test_missing_and_corrupt_result_files(tmp_path):
    with pytest.raises(ResultFileError) as e:
        build_scene(tmp_path / "nope.npz")
    assert "not found" in _one_line(e.value)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ResultFileError) as e:
        build_scene(bad)
    assert "corrupt" in _one_line(e.value)


def _copy_result(src: Path, dst: Path, edit) -> Path:
    res = SimulationResult.load(src)
    edit(res)
    return res.save(dst)


def test_model_missing_or_not_matching(short_result, tmp_path):
    # the metadata (.json) is gone: no robot model
    no_json = _copy_result(short_result, tmp_path / "a.npz", lambda r: None)
    no_json.with_suffix(".json").unlink()
    with pytest.raises(RobotModelError) as e:
        build_scene(no_json)
    assert "no robot model" in _one_line(e.value)
    # q has a column too many for the model
    wide = _copy_result(
        short_result, tmp_path / "b.npz", lambda r: setattr(r, "q", np.hstack([r.q, np.zeros((len(r.t), 1))]))
    )
    with pytest.raises(RobotModelError) as e:
        build_scene(wide)
    assert "7 coordinates" in _one_line(e.value) and "do not match" in str(e.value)

    # another robot (link1 0.2 m longer, same coordinates): the saved path does not follow
    def longer(r):
        from micromacro.results.schema import describe_robot, robot_from_description

        r.metadata["plant"] = describe_robot(
            robot_from_description(r.metadata["plant"]).with_parameters(lengths={"link1": 1.2})
        )

    other = _copy_result(short_result, tmp_path / "c.npz", longer)
    with pytest.raises(RobotModelError) as e:
        build_scene(other)
    assert "do not match" in _one_line(e.value)
    # the model's URDF neither saved nor on disk
    gone = _copy_result(
        short_result, tmp_path / "d.npz", lambda r: r.metadata["plant"].update(urdf_xml=None, urdf="/nowhere/x.urdf")
    )
    with pytest.raises(RobotModelError) as e:
        build_scene(gone)
    assert "cannot be found" in _one_line(e.value)


def test_port_in_use(short_result):
    with socket.socket() as s:
        s.bind(("", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ViewerError) as e:
            view_result(short_result, port=port)
        assert f"port {port} is in use" in _one_line(e.value)


def test_command_line_errors_are_one_line(short_result, tmp_path, monkeypatch, capsys):
    """``micromacro view`` prints each error as one line (no traceback) and exits with 2."""
    monkeypatch.setattr(cli, "COMMANDS", {"view": "micromacro.cli.view"})
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"\x00" * 10)
    with socket.socket() as s:
        s.bind(("", 0))
        s.listen()
        busy = s.getsockname()[1]
        for argv in (
            ["view", str(tmp_path / "missing.npz")],
            ["view", str(bad), "--html", str(tmp_path / "x.html")],
            ["view", str(short_result), "--port", str(busy)],
            ["view", str(short_result), "--magnify", "-3", "--html", str(tmp_path / "y.html")],
        ):
            assert cli.main(argv) == 2
            err = capsys.readouterr().err
            assert err.count("\n") == 1 and err.startswith("micromacro view: error: "), err
    assert not (tmp_path / "x.html").exists()


def test_command_line_writes_html(short_result, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(cli, "COMMANDS", {"view": "micromacro.cli.view"})
    out = tmp_path / "v.html"
    assert cli.main(["view", str(short_result), "--html", str(out), "--magnify", "20"]) == 0
    assert "deflection \u00d720" in out.read_text()
    assert str(out) in capsys.readouterr().out


@pytest.mark.parametrize("inherited", ["default", "ignored"])
def test_served_viewer(short_result, tmp_path, inherited):
    """Without --html: a meshcat server on a free port, its URL printed, served until Ctrl-C
    (exit status 0, the server process gone); also when it starts with Ctrl-C ignored (inherited
    from its parent: a child keeps an ignored signal ignored, and the viewer then never stopped)."""
    code = f"import sys; from micromacro.viz.command import view_result; sys.exit(view_result({str(short_result)!r}))"
    parent = signal.signal(signal.SIGINT, signal.SIG_IGN if inherited == "ignored" else signal.default_int_handler)
    try:
        pipes = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE}
        proc = subprocess.Popen([sys.executable, "-c", code], **pipes, text=True, start_new_session=True)
    finally:
        signal.signal(signal.SIGINT, parent)
    try:
        line = proc.stdout.readline()
        url = re.search(r"(http://\S+)", line)
        assert url, line + proc.stderr.read()
        with urllib.request.urlopen(url.group(1), timeout=10) as r:
            assert r.status == 200 and b"meshcat" in r.read().lower()
        port = int(re.search(r":(\d+)/", url.group(1)).group(1))
        proc.send_signal(signal.SIGINT)
        # a hang guard, not a speed test: a loaded 2-core machine took over 20 s (a fresh clone's run)
        assert proc.wait(timeout=90) == 0
        time.sleep(0.2)
        with socket.socket() as s:  # the server is gone: its port is free again
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(("", port))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.parametrize("name", ["SIGINT", "SIGTERM"])
def test_a_stop_during_the_servers_poll_is_raised_after_it(name):
    """Ctrl-C (or SIGTERM) arriving while the served viewer polls its server is raised once the
    poll has returned, never inside it: raised inside ``Popen.poll()`` it can leave Popen's waitpid
    lock taken and the server's close() waiting for ever (the served viewer's intermittent hang).
    The signal arrives in the middle of a stand-in poll; blocking it in the main thread would not
    do (another thread takes it and Python raises it here all the same)."""
    from micromacro.viz import command

    signum = getattr(signal, name)
    expected = KeyboardInterrupt if signum == signal.SIGINT else command.Stopped
    calls: list[str] = []

    class Proc:
        returncode = None

        def poll(self) -> int | None:
            if calls:  # a fail-safe: the signal was lost (the test fails, it does not hang)
                self.returncode = 0
                return 0
            calls.append("poll begins")
            os.kill(os.getpid(), signum)  # delivered now, at the next bytecodes
            until = time.monotonic() + 0.2  # the rest of the poll (its lock taken until here), long enough
            while time.monotonic() < until:  # for another thread to take the signal
                pass
            calls.append("poll ends")
            return None

    import threading

    server = object.__new__(command.Server)
    server.proc, server.port = Proc(), 0
    idle = threading.Event()
    other = threading.Thread(target=idle.wait)  # a thread that takes signals (as BLAS's, the reader's)
    other.start()
    sigint = signal.signal(signal.SIGINT, signal.default_int_handler)  # Python's, as the CLI has it
    try:
        with command._stop_on(command.STOP_SIGNALS), pytest.raises(expected):
            server.wait()
    finally:
        signal.signal(signal.SIGINT, sigint)
        idle.set()
        other.join()
    assert calls == ["poll begins", "poll ends"]


def test_core_does_not_import_the_viewer():
    code = (
        "import sys, micromacro, micromacro.cli, micromacro.simulation, micromacro.studies.scenarios, "
        "micromacro.cli.view; "
        "print(any(m.startswith('micromacro.viz') or m == 'meshcat' for m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_magnify_must_be_positive(short_result):
    with pytest.raises(MicromacroError):
        build_scene(short_result, magnify=0.0)
    meta = json.loads(Path(short_result).with_suffix(".json").read_text())
    assert "plant" in meta and os.path.exists(short_result)


# ------------------------------------------------------------------------------ the registry
def test_the_viewer_plugs_its_command_in_through_an_entry_point():
    from micromacro.cli import registry

    ep = registry.plugin_commands()["view"]
    assert ep.group == registry.GROUP == "micromacro.commands" and ep.value == "micromacro.viz.cli:add_parser"
    # building the command line loads the viewer's command module, not meshcat nor the scene
    code = (
        "import sys; from micromacro.cli import get_argument_parser; p = get_argument_parser(); "
        "print('micromacro.viz.cli' in sys.modules, any(m in ('meshcat', 'micromacro.viz.scene') for m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "False"]


@pytest.mark.parametrize("argv", [["view", "r.npz"], ["view", "--html", "x.html", "r.npz"], ["view", "--help"]])
def test_without_the_viewer_view_says_so_in_one_line(monkeypatch, capsys, tmp_path, argv):
    from micromacro.cli import registry
    from micromacro.cli import view as cli_view

    monkeypatch.setattr(registry, "plugin_commands", dict)
    monkeypatch.setattr(cli, "COMMANDS", {"view": "micromacro.cli.view"})
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("micromacro view: error: the viewer is not installed"), err
    with pytest.raises(MicromacroError, match="the viewer is not installed"):
        cli_view.view(tmp_path / "r.npz")  # what reproduce --view calls


def test_viewer_errors_carry_their_context(short_result, tmp_path):
    from micromacro.exceptions import RobotModelError as CoreRobotModelError
    from micromacro.exceptions import ViewerError as CoreViewerError

    assert RobotModelError is CoreRobotModelError and ViewerError is CoreViewerError  # one definition
    with socket.socket() as s:
        s.bind(("", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ViewerError) as e:
            view_result(short_result, port=port)
        assert e.value.port == port
    no_json = _copy_result(short_result, tmp_path / "a.npz", lambda r: None)
    no_json.with_suffix(".json").unlink()
    with pytest.raises(RobotModelError) as e:
        build_scene(no_json)
    assert e.value.path == str(no_json) and e.value.robot == "plant"
    with pytest.raises(ResultFileError) as e:
        build_scene(tmp_path / "nope.npz")
    assert e.value.path == str(tmp_path / "nope.npz")


def test_a_registered_command_that_cannot_load_fails_in_one_line(monkeypatch, capsys):
    from importlib.metadata import EntryPoint

    from micromacro.cli import registry

    broken = EntryPoint(name="view", value="micromacro.no_such_module:add_parser", group=registry.GROUP)
    monkeypatch.setattr(registry, "plugin_commands", lambda: {"view": broken})
    monkeypatch.setattr(cli, "COMMANDS", {"view": "micromacro.cli.view"})
    assert cli.main(["view", "r.npz"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot be loaded: ModuleNotFoundError" in err, err


def test_the_result_schema_round_trips(short_result):
    """What the simulator wrote is what :func:`result_metadata` builds from the robots, the
    controller settings and the path rebuilt from it (one format, read and written by the
    schema); the viewer's modules import no simulator to read it."""
    from micromacro.results import schema

    meta = SimulationResult.load(short_result).metadata
    plant = schema.robot_from_description(meta["plant"])
    nominal = schema.robot_from_description(meta["nominal"], robot="nominal")
    path = schema.path_from_description(meta["path"])
    built = schema.result_metadata(plant, nominal, meta["controller"], path, meta["macro_tip_frame"])
    assert json.loads(json.dumps(built)) == {k: meta[k] for k in built}  # tuples are written as lists
    assert schema.controller_from_metadata(meta).config.to_dict() == meta["controller"]
    code = (
        "import sys, micromacro.viz.scene, micromacro.viz.export, micromacro.viz.command; "
        "print(sorted(m for m in sys.modules if m.startswith(('micromacro.simulation', 'micromacro.studies'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
