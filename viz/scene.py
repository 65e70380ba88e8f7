"""The viewer's scene: a simulation result turned into meshcat commands, once, then either sent
to a meshcat server or written into a self-contained HTML page.

Scene tree (meshcat paths; every node below ``/meshcat`` is in the model's world frame, and
``/meshcat`` itself only translates the workspace centre to the viewer's origin, where meshcat's
camera looks)::

    /meshcat/robot/<link>          the plant, drawn from its expanded URDF's visuals (animated)
    /meshcat/reference/<link>      translucent ghost: the rigid robot at the reference angles
    /meshcat/markers/end_effector  the drawn end-effector frame (animated)
    /meshcat/markers/macro_tip     the drawn macro tip (animated)
    /meshcat/paths/desired         the desired path p_d(t) (a band)
    /meshcat/paths/end_effector/k  the end-effector trail (pieces shown as the motion reaches them)
    /meshcat/paths/macro_tip/k     the macro-tip trail (drawn, i.e. magnified, configuration)
    /meshcat/label                 "deflection x k" as a text texture
    /meshcat/grid, /meshcat/origin a grid in the motion plane and the world axes

The payload is drawn as part of the robot (its URDF visual).
"""

from __future__ import annotations

import math
import os
import warnings as _warnings
from dataclasses import dataclass, field
from typing import TypedDict

import numpy as np
from numpy.typing import NDArray

from micromacro.exceptions import ParameterError
from micromacro.model.robot import FlexibleRobot
from micromacro.results.result import SimulationResult

from .animation import (
    DEFAULT_FPS,
    Frames,
    automatic_magnification,
    drawn_configurations,
    frames_of,
    placements,
    transform_clip,
    visibility_clip,
)
from .backend import Animation, SetAnimation, meshcat, mg
from .page import Command, page
from .robots import Visual, link_visuals, load_result, plant_robot, reference_joints, slice_flexible
from .theme import COLORS, REFERENCE_OPACITY

Array = NDArray[np.float64]
ROOT = "/meshcat"
PATHS = {
    "end_effector": f"{ROOT}/markers/end_effector",
    "macro_tip": f"{ROOT}/markers/macro_tip",
    "robot": f"{ROOT}/robot",
    "reference": f"{ROOT}/reference",
}
MAX_TRAIL_PIECES = 150
ASSUMED_ASPECT = 16 / 10  # width / height the camera distance is fitted for
FOV_DEG = 30.0  # [deg] vertical field of view (meshcat's default 75 distorts a figure-like view)
REFERENCE_TOLERANCE = 1e-6  # [m] rebuilt reference vs the saved reference macro tip


# ------------------------------------------------------------------------------ recording
class RecordingWindow:
    """A stand-in for meshcat's ``ViewerWindow`` that records the commands instead of sending
    them, so that a ``meshcat.Visualizer`` builds a scene without any server; ``get_scene``
    makes ``Visualizer.static_html()`` work offline."""

    def __init__(self) -> None:
        self.commands: list[Command] = []
        self.web_url = None

    def send(self, command: Command) -> None:
        self.commands.append(command)

    def get_scene(self) -> str:
        return page(self.commands)


class TextTexture(mg.Texture):
    """The meshcat viewer's ``_text`` texture (text drawn on a 256 x 256 canvas; the viewer
    supports it, meshcat-python 0.3.2 has no class for it)."""

    def __init__(self, text: str, font_size: int = 40, font_face: str = "sans-serif") -> None:
        super().__init__()
        self.text, self.font_size, self.font_face = text, font_size, font_face

    def lower(self, object_data: object) -> dict[str, object]:
        return {
            "uuid": self.uuid,
            "type": "_text",
            "text": self.text,
            "font_size": self.font_size,
            "font_face": self.font_face,
        }


class Plane(mg.Geometry):
    """three.js ``PlaneGeometry`` (in the local x-y plane, facing +z)."""

    def __init__(self, width: float, height: float) -> None:
        super().__init__()
        self.width, self.height = width, height

    def lower(self, object_data: object) -> dict[str, object]:
        return {"uuid": self.uuid, "type": "PlaneGeometry", "width": self.width, "height": self.height}


# ------------------------------------------------------------------------------ the scene
@dataclass
class ViewerScene:
    """A result ready to show: the meshcat commands that build and animate it.

    Attributes:
        name: the result's name (its file stem or scenario name).
        commands: meshcat commands (``SetObject``, ``SetTransform``, ``SetProperty``,
            ``SetAnimation``) in order.
        animation: the meshcat ``Animation`` (``clips`` by node path).
        frames: the frames (result times, coordinates, end-effector).
        magnify: the deflection magnification factor drawn.
        fps: clip frames per second (frame k plays at k / fps s).
        offset: translation [m] applied to ``/meshcat`` (minus the workspace centre).
        camera: the camera's position [m] in the viewer's world (it looks at the origin, z up).
        fov: the camera's vertical field of view [deg].
        warnings: what could not be drawn (meshes not found, reference not rebuilt).
        paths: meshcat paths of the main nodes (see :data:`PATHS`).
    """

    name: str
    commands: list[Command]
    animation: Animation
    frames: Frames
    magnify: float
    fps: float
    offset: Array
    warnings: list[str] = field(default_factory=list)
    paths: dict[str, str] = field(default_factory=lambda: dict(PATHS))
    t0: float = 0.0
    has_reference: bool = False
    camera: Array = field(default_factory=lambda: np.zeros(3))
    fov: float = FOV_DEG

    @property
    def duration(self) -> float:
        """Play time [s] of one pass of the animation."""
        return (len(self.frames.times) - 1) / self.fps

    @property
    def label(self) -> str:
        return f"deflection \u00d7{self.magnify:g}"

    def html(self) -> str:
        """One self-contained HTML page (viewer JavaScript included) playing the animation."""
        return page(self.commands, scene=self)

    def send_to(self, vis: meshcat.Visualizer) -> meshcat.Visualizer:
        """Send the scene to a meshcat visualizer (its server keeps it for every browser)."""
        for cmd in self.commands:
            vis.window.send(cmd)
        return vis


class SceneOptions(TypedDict, total=False):
    """The keyword options of :func:`build_scene` that :func:`~micromacro.viz.export.export_html`
    and :func:`~micromacro.viz.command.show` pass on (``**options``)."""

    fps: float
    speed: float
    loop: bool
    reference: bool


SceneSource = SimulationResult | str | os.PathLike[str]
"""What :func:`build_scene` turns into a scene: a result or the path of its ``.npz``."""


def build_scene(
    result: SceneSource,
    magnify: float | None = None,
    *,
    fps: float = DEFAULT_FPS,
    speed: float = 1.0,
    loop: bool = True,
    reference: bool = True,
) -> ViewerScene:
    """Turn a result (or a result file) into a :class:`ViewerScene`.

    Args:
        result: a :class:`SimulationResult` or the path of its ``.npz``.
        magnify: deflection magnification factor (elastic coordinates are multiplied by it
            before drawing); default: automatic (peak macro-tip deviation drawn as ~10 % of the
            arm length, see :func:`automatic_magnification`).
        fps: frames per second of result time.
        speed: playback speed (1 = real time); meshcat's ``timeScale`` control changes it live.
        loop: repeat the animation (else it plays once).
        reference: draw the ghost of the rigid reference (re-solved from the result, ~1 s).

    Raises:
        ResultFileError: a missing or corrupt file; RobotModelError: no or a mismatched model.
    """
    res, name = load_result(result)
    where = str(result) if not isinstance(result, SimulationResult) else "the result"
    warnings: list[str] = []
    plant = plant_robot(res, where)
    if magnify is not None and not (math.isfinite(magnify) and magnify > 0):
        raise ParameterError(f"magnify must be a factor > 0, got {magnify}")
    if not (math.isfinite(speed) and speed > 0):
        raise ParameterError(f"speed must be > 0, got {speed}")
    factor = float(magnify) if magnify is not None else automatic_magnification(res, plant)
    frames = frames_of(res, fps)
    clip_fps = frames.fps * speed
    last = len(frames.times) - 1
    q_draw = drawn_configurations(plant, frames.q, factor)

    # the plant: one node per link that carries visuals, plus the two markers
    visuals = slice_flexible(plant, link_visuals(plant.expanded_tree(), plant.source_path, warnings))
    links = list(dict.fromkeys(v.link for v in visuals))
    if res.constrained:
        tip_frame = str(res.metadata.get("macro_tip_frame") or _macro_tip_frame(res, plant))
    else:  # no macro tip without the constraint controller: the first recorded frame is marked
        tip_frame = next(iter(res.frames), plant.end_effector_frame)
        reference = False  # and no rigid reference
    marker_frames = [plant.end_effector_frame, tip_frame]
    mats = placements(plant, q_draw, links + marker_frames)
    ee_mats, tip_mats = mats[:, len(links)], mats[:, len(links) + 1]

    # the rigid reference (ghost)
    ghost_links: list[str] = []
    ghost_visuals: list[Visual] = []
    ghost_mats = np.zeros((len(frames.times), 0, 4, 4))
    if reference:
        try:
            rigid, joints = reference_joints(res, frames.times, where)
            ghost_visuals = link_visuals(rigid.expanded_tree(), rigid.source_path, None)
            ghost_links = list(dict.fromkeys(v.link for v in ghost_visuals))
            ghost_mats = placements(rigid, joints, [*ghost_links, tip_frame])
            saved = np.column_stack([np.interp(frames.times, res.t, c) for c in res.reference_macro_tip.T])
            gap = float(np.max(np.linalg.norm(ghost_mats[:, -1, :3, 3] - saved, axis=1)))
            if gap > REFERENCE_TOLERANCE:
                warnings.append(
                    f"the rebuilt rigid reference differs from the saved one by up to {gap:.3g} m (drawn anyway)"
                )
            ghost_mats = ghost_mats[:, :-1]
        except Exception as e:  # the ghost is optional: any failure to rebuild it is reported, not fatal
            warnings.append(f"the rigid reference is not drawn: {e}")
            ghost_links, ghost_visuals = [], []

    # the view: workspace box, camera and label placement
    pts = [res.ee, tip_mats[:, :3, 3], mats[:, :, :3, 3].reshape(-1, 3)]
    if res.desired.shape[-1] == 3:
        pts.insert(0, res.desired)
    if ghost_links:
        pts.append(ghost_mats[:, :, :3, 3].reshape(-1, 3))
    view = _View(np.vstack(pts))

    rec = RecordingWindow()
    vis = meshcat.Visualizer(window=rec)
    anim = Animation(default_framerate=clip_fps)
    _setup_viewer(vis, view)

    for i, v in enumerate(visuals):
        geom, origin = v.geometry()
        node = vis[f"robot/{_node(v.link)}/{i}"]
        node.set_object(geom, _material(v.rgba))
        node.set_transform(origin)
    for j, link in enumerate(links):
        anim.clips[vis[f"robot/{_node(link)}"].path] = transform_clip(mats[:, j], clip_fps)
    for i, v in enumerate(ghost_visuals):
        geom, origin = v.geometry()
        node = vis[f"reference/{_node(v.link)}/{i}"]
        node.set_object(geom, _ghost_material())
        node.set_transform(origin)
    for j, link in enumerate(ghost_links):
        anim.clips[vis[f"reference/{_node(link)}"].path] = transform_clip(ghost_mats[:, j], clip_fps)
    for key, m, r in (("end_effector", ee_mats, 0.012), ("macro_tip", tip_mats, 0.012)):
        vis[f"markers/{key}/ball"].set_object(mg.Sphere(r), mg.MeshLambertMaterial(color=COLORS[key]))
        anim.clips[vis[f"markers/{key}"].path] = transform_clip(m, clip_fps)

    # paths: desired (static band) and the two trails, revealed piece by piece
    lift = view.normal * 0.002
    band = _ribbon(res.desired - lift, 0.035, view.normal) if res.desired.shape[-1] == 3 else None
    if band is not None:
        vis["paths/desired"].set_object(band, _flat(COLORS["desired"], 0.45))
    ee_trail = frames.ee
    for key, trail in (("end_effector", ee_trail), ("macro_tip", tip_mats[:, :3, 3])):
        step = max(1, math.ceil(last / MAX_TRAIL_PIECES))
        for piece, a in enumerate(range(0, max(last, 1), step)):
            b = min(a + step, last)
            geom = _ribbon(trail[a : b + 1] + lift, 0.012, view.normal)
            if geom is None:
                continue
            path = vis[f"paths/{key}/{piece}"]
            path.set_object(geom, _flat(COLORS[key], 1.0))
            anim.clips[path.path] = visibility_clip(b, last, clip_fps)

    label = f"deflection \u00d7{factor:g}"
    size = view.label_size
    vis["label"].set_object(
        Plane(size, size), mg.MeshBasicMaterial(map=TextTexture(label), transparent=True, opacity=1.0)
    )
    vis["label"].set_transform(view.label_pose)

    vis.set_animation(anim, play=True, repetitions=math.inf if loop else 1)
    commands = rec.commands
    assert isinstance(commands[-1], SetAnimation)
    for w in warnings:
        _warnings.warn(w, stacklevel=2)
    return ViewerScene(
        name=name,
        commands=commands,
        animation=anim,
        frames=frames,
        magnify=factor,
        fps=clip_fps,
        offset=-view.centre,
        warnings=warnings,
        t0=float(frames.times[0]),
        has_reference=bool(ghost_links),
        camera=view.eye * view.distance,
    )


def _macro_tip_frame(res: SimulationResult, plant: FlexibleRobot) -> str:
    ctrl = res.metadata.get("controller")
    if isinstance(ctrl, dict) and ctrl.get("constraint_joints"):
        return str(ctrl["constraint_joints"][0])
    return plant.end_effector_frame


def _node(name: str) -> str:
    return name.replace("/", "_") or "_"


def _hex(rgba: tuple[float, float, float, float]) -> int:
    r, g, b = (min(255, max(0, round(255 * c))) for c in rgba[:3])
    return (r << 16) | (g << 8) | b


def _material(rgba: tuple[float, float, float, float]) -> mg.Material:
    return mg.MeshLambertMaterial(color=_hex(rgba), opacity=float(rgba[3]))


def _ghost_material() -> mg.Material:
    # drawn behind the plant where they coincide (polygon offset), never hiding it (no depth write)
    return mg.MeshLambertMaterial(
        color=COLORS["reference"],
        opacity=REFERENCE_OPACITY,
        transparent=True,
        depthWrite=False,
        polygonOffset=True,
        polygonOffsetFactor=2.0,
        polygonOffsetUnits=2.0,
    )


def _flat(color: int, opacity: float) -> mg.Material:
    return mg.MeshBasicMaterial(color=color, opacity=opacity, transparent=opacity < 1.0, depthWrite=opacity >= 1.0)


def _ribbon(points: Array, width: float, normal: Array) -> mg.Geometry | None:
    """A polyline as two crossed strips ``width`` wide (WebGL draws lines one pixel wide): one
    in the plane normal to ``normal`` (seen flat from the camera), one along ``normal``."""
    p = np.asarray(points, dtype=float)
    if len(p) < 2:
        return None
    keep = np.concatenate([[True], np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-9])
    p = p[keep]
    if len(p) < 2:
        return None
    tangent = np.gradient(p, axis=0)
    side = np.cross(normal, tangent)
    norm = np.linalg.norm(side, axis=1)
    fallback = _perpendicular(normal)
    side = np.where(norm[:, None] > 1e-12, side / np.maximum(norm, 1e-300)[:, None], fallback)
    h = 0.5 * width
    n = len(p)
    verts = np.vstack([p + h * side, p - h * side, p + h * normal, p - h * normal])
    faces = []
    for s in (0, 2):
        a, b = s * n, (s + 1) * n
        i = np.arange(n - 1)
        faces.append(np.column_stack([a + i, b + i, a + i + 1]))
        faces.append(np.column_stack([a + i + 1, b + i, b + i + 1]))
    return mg.TriangularMeshGeometry(verts, np.vstack(faces))


def _perpendicular(v: Array) -> Array:
    a = np.eye(3)[int(np.argmin(np.abs(v)))]
    w = np.cross(v, a)
    return w / np.linalg.norm(w)


class _View:
    """Where the camera looks from, fitted to the workspace points (model world frame).

    A planar motion is seen along its plane normal (tilted by 12 degrees when the normal is the
    vertical, meshcat's camera up-axis); a spatial one from an oblique corner."""

    TILT = math.radians(12.0)

    def __init__(self, pts: Array) -> None:
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        centre = 0.5 * (lo + hi)
        _, s, vt = np.linalg.svd(pts - pts.mean(axis=0), full_matrices=False)
        planar = len(s) == 3 and s[2] <= 0.05 * max(s[0], 1e-12)
        z = np.array([0.0, 0.0, 1.0])
        normal = vt[2] if planar else z
        if np.dot(normal, z) < 0 or (abs(np.dot(normal, z)) < 1e-9 and np.dot(normal, [1.0, -1.0, 0.0]) < 0):
            normal = -normal
        if abs(np.dot(normal, z)) > 0.9:
            normal = z
            eye = math.cos(self.TILT) * z - math.sin(self.TILT) * np.array([0.0, 1.0, 0.0])
        elif planar:
            eye = normal
        else:
            eye = np.array([1.0, -1.0, 0.8]) / np.linalg.norm([1.0, -1.0, 0.8])
        fwd = -eye
        right = np.cross(fwd, z)
        right = right / np.linalg.norm(right) if np.linalg.norm(right) > 1e-9 else np.array([1.0, 0.0, 0.0])
        up = np.cross(right, fwd)
        rel = pts - centre
        pr, pu = rel @ right, rel @ up
        centre = centre + right * 0.5 * (pr.max() + pr.min()) + up * 0.5 * (pu.max() + pu.min())
        w, h = max(float(np.ptp(pr)), 0.2), max(float(np.ptp(pu)), 0.2)
        extent = max(w, h)
        self.label_size = 0.36 * extent
        # the label: below the workspace, left-aligned (its text fills the middle of the square)
        label_centre = centre - right * (0.5 * w - 0.5 * self.label_size) - up * (0.5 * h + 0.06 * self.label_size)
        pose = np.eye(4)
        pose[:3, :3] = np.column_stack([right, up, -fwd])
        pose[:3, 3] = label_centre
        self.label_pose = pose
        h_fit = h + 0.25 * self.label_size
        centre = centre - up * 0.125 * self.label_size
        half = 0.5 * max(h_fit, w / ASSUMED_ASPECT) * 1.25
        self.distance = half / math.tan(math.radians(FOV_DEG / 2)) + 0.5 * float(np.ptp(rel @ fwd))
        self.centre = centre
        self.eye = eye
        self.normal = normal
        self.right, self.up = right, up
        self.lo, self.hi = lo, hi
        self.extent = extent


def _setup_viewer(vis: meshcat.Visualizer, view: _View) -> None:
    """Background, camera, the grid and axes in the model frame (meshcat's own are hidden, as
    ``/meshcat`` is translated)."""
    vis["/Background"].set_property("top_color", [0.98, 0.98, 0.99])
    vis["/Background"].set_property("bottom_color", [0.82, 0.85, 0.90])
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    o = view.eye * view.distance  # camera offset from the centre, world frame
    # meshcat's camera sits in /Cameras/default/rotated, rotated +90 deg about x: (x, y, z)_rot = (x, z, -y)_world
    camera = vis["/Cameras/default/rotated/<object>"]
    camera.set_property("fov", FOV_DEG)
    camera.set_property("position", [float(o[0]), float(o[2]), float(-o[1])])
    offset = np.eye(4)
    offset[:3, 3] = -view.centre
    vis.set_transform(offset)
    # a grid in the motion plane (world-axis aligned), slightly behind everything
    k = int(np.argmax(np.abs(view.normal)))
    a, b = [i for i in range(3) if i != k]
    step = _nice(view.extent / 8)
    lo, hi = view.lo - step, view.hi + step
    plane = view.lo[k] - 0.1 * step if view.normal[k] > 0 else view.hi[k] + 0.1 * step
    segs = []
    for axis, other in ((a, b), (b, a)):
        for x in np.arange(math.floor(lo[axis] / step) * step, hi[axis] + 1e-9, step):
            p0, p1 = np.zeros(3), np.zeros(3)
            p0[axis] = p1[axis] = x
            p0[other], p1[other] = math.floor(lo[other] / step) * step, hi[other]
            p0[k] = p1[k] = plane
            segs += [p0, p1]
    if segs:
        lines = mg.PointsGeometry(np.array(segs).T.astype(np.float32))
        vis["grid"].set_object(mg.LineSegments(lines, mg.LineBasicMaterial(color=0xB8BEC8)))
    vis["origin"].set_object(mg.triad(0.25 * step * 2))


def _nice(x: float) -> float:
    e = math.floor(math.log10(max(x, 1e-9)))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10**e >= x:
            return m * 10**e
    return 10.0 ** (e + 1)  # pragma: no cover
