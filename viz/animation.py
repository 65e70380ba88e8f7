"""The numbers behind the animation: frame times, drawn configurations, placements, tracks.

Frames. The animation plays in real time: frame ``k`` is shown at ``k / fps`` seconds after the
result's first sample. When the result's samples are evenly spaced (every result of
:func:`micromacro.simulation.simulate` is), the frames are every ``stride``-th sample, ``stride``
chosen so that the frame rate is nearest the requested one (30 fps from 100 Hz samples gives
every 3rd sample, 33.3 fps): the frames are the result's own samples, nothing is interpolated.
Otherwise the coordinates are interpolated linearly onto a uniform grid.

Deformation. The robot is drawn from the expanded rigid-segment model, the very model the
dynamics use: for the drawn configuration ``q_draw = [theta; k e]`` (the elastic coordinates
``e`` multiplied by the magnification factor ``k``), Pinocchio's forward kinematics at
``P q_draw`` places every segment of every flexible link, and each segment carries its slice of
the link's box visual. With ``k = 1`` the drawing is exactly the simulated robot.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from micromacro.exceptions import ParameterError
from micromacro.model.robot import FlexibleRobot
from micromacro.results.result import SimulationResult

from .backend import AnimationClip, AnimationTrack

Array = NDArray[np.float64]
DEFAULT_FPS = 30.0
TARGET_DEVIATION = 0.10  # the automatic factor draws the peak macro-tip deviation as 10 % of the arm


@dataclass
class Frames:
    """The animation frames.

    Attributes:
        times: result time of each frame [s], shape (F,).
        q: coordinates at each frame, shape (F, n).
        ee: the result's end-effector position at each frame [m], shape (F, 3).
        fps: frames per second of result time (the clip plays at ``fps * speed``).
        indices: the result samples the frames are (``None`` when interpolated).
    """

    times: Array
    q: Array
    ee: Array
    fps: float
    indices: NDArray[np.int64] | None


def frames_of(result: SimulationResult, fps: float = DEFAULT_FPS) -> Frames:
    """Resample ``result`` at about ``fps`` frames per second (see the module docstring)."""
    if not (math.isfinite(fps) and fps > 0):
        raise ParameterError(f"fps must be > 0, got {fps}")
    t = np.asarray(result.t, dtype=float)
    if len(t) == 0:
        raise ParameterError("the result holds no samples")
    if len(t) == 1:
        return Frames(t.copy(), result.q.copy(), result.ee.copy(), fps, np.array([0]))
    d = np.diff(t)
    if np.any(d <= 0):
        raise ParameterError("the result's times are not increasing")
    dt = float(d.mean())
    if np.allclose(d, dt, rtol=1e-6, atol=1e-12):
        stride = max(1, round(1.0 / (fps * dt)))
        idx = np.arange(0, len(t), stride)
        return Frames(t[idx], result.q[idx], result.ee[idx], 1.0 / (stride * dt), idx)
    n = math.floor((t[-1] - t[0]) * fps + 1e-9) + 1
    times = t[0] + np.arange(n) / fps
    q = np.column_stack([np.interp(times, t, c) for c in result.q.T])
    ee = np.column_stack([np.interp(times, t, c) for c in result.ee.T])
    return Frames(times, q, ee, fps, None)


def drawn_configurations(robot: FlexibleRobot, q: Array, factor: float) -> Array:
    """``q`` with the elastic coordinates multiplied by ``factor``, shape (F, n)."""
    out = np.array(q, dtype=float, copy=True)
    out[:, robot.n_rigid :] *= factor
    return out


def placements(robot: FlexibleRobot, q: Array, frames: list[str]) -> Array:
    """World placements (4x4) of the named frames of the expanded model at each configuration,
    shape (F, len(frames), 4, 4): Pinocchio's forward kinematics at ``P q`` (in a Pinocchio
    ``Data`` of its own: the robot's model is only read)."""
    ids = [frame_id(robot, f) for f in frames]
    out = np.empty((len(q), len(ids), 4, 4))
    model = robot.model
    data = model.createData()
    for k, qk in enumerate(q):
        pin.framesForwardKinematics(model, data, robot.projection @ qk)
        for j, fid in enumerate(ids):
            out[k, j] = data.oMf[fid].homogeneous
    return out


def frame_id(robot: FlexibleRobot, name: str) -> int:
    """The frame of a link (its body frame) or of any other frame of the expanded model."""
    model = robot.model
    if model.existFrame(name, pin.FrameType.BODY):
        return model.getFrameId(name, pin.FrameType.BODY)
    return robot.frame_id(name)  # raises FrameNotFound with the valid names


def arm_length(robot: FlexibleRobot) -> float:
    """Length [m] of the kinematic chain from the root to the end-effector at the neutral
    configuration: the sum of the distances between consecutive joint origins (segments
    included), plus the last joint to the end-effector frame."""
    model = robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.zeros(model.nq))
    fid = robot.end_effector_frame_id
    chain = []
    j = model.frames[fid].parentJoint
    while j > 0:
        chain.append(data.oMi[j].translation.copy())
        j = model.parents[j]
    chain.reverse()
    pts = [np.zeros(3), *chain, data.oMf[fid].translation.copy()]
    return float(sum(np.linalg.norm(b - a) for a, b in itertools.pairwise(pts)))


def automatic_magnification(result: SimulationResult, robot: FlexibleRobot) -> float:
    """The factor that draws the peak macro-tip deviation (``result.macro_deviation``, the macro
    tip's distance from where rigid links would put it) as about 10 % of the arm length, rounded
    down to 1, 2 or 5 times a power of ten; 1 when the deviation is already that large (or zero)."""
    peak = float(np.max(result.macro_deviation)) if len(result.t) else 0.0
    if not (math.isfinite(peak) and peak > 0.0) or robot.n_elastic == 0:
        return 1.0
    raw = TARGET_DEVIATION * arm_length(robot) / peak
    if raw <= 1.0:
        return 1.0
    e = math.floor(math.log10(raw))
    for m in (5.0, 2.0, 1.0):
        if m * 10.0**e <= raw * (1 + 1e-12):
            return m * 10.0**e
    return 10.0**e  # pragma: no cover


def transform_clip(mats: Array, fps: float) -> AnimationClip:
    """A meshcat clip moving a node through the placements ``mats`` (F, 4, 4), one key per frame."""
    frames = list(range(len(mats)))
    quat = Rotation.from_matrix(mats[:, :3, :3]).as_quat()  # (x, y, z, w): three.js order
    for k in range(1, len(quat)):  # keep consecutive quaternions on the same hemisphere
        if np.dot(quat[k], quat[k - 1]) < 0:
            quat[k] = -quat[k]
    clip = AnimationClip(fps=fps)
    clip.tracks["position"] = AnimationTrack("position", "vector3", frames, mats[:, :3, 3].tolist())
    clip.tracks["quaternion"] = AnimationTrack("quaternion", "quaternion", frames, quat.tolist())
    return clip


def visibility_clip(show_from: int, last: int, fps: float) -> AnimationClip:
    """A clip hiding a node until frame ``show_from`` (and keeping the clip ``last`` frames long)."""
    clip = AnimationClip(fps=fps)
    frames = sorted({0, show_from, last})
    clip.tracks["visible"] = AnimationTrack("visible", "boolean", frames, [f >= show_from for f in frames])
    return clip
