"""Forward kinematics of the segment chain compiled, for recording frames over a whole run.

A result records chosen frames at every output time (thousands of samples); Pinocchio's forward
kinematics costs about 2 us a sample, its frame queries about 1.5 us each from Python. Every joint
of the expanded model is revolute or prismatic with one coordinate, so the placements are a
product of constant placements and rotations about (or translations along) fixed axes:

    oMi[i] = oMi[parent(i)] * jointPlacement[i] * exp(axis_i q_i),   oMf = oMi[parent(f)] * f.placement

and a frame's world-aligned linear velocity is the sum over the joints that support it,
v_f = sum_j q_j' (a_j x (p_f - o_j)) for a revolute joint (a_j its world axis, o_j its origin) and
q_j' a_j for a prismatic one. :class:`ChainModel` holds the chain's constants (read from the
Pinocchio model), :func:`frame_motion` evaluates a whole run in one compiled call; the test
(``tests/test_kinematics.py``) holds it to Pinocchio's own to 1e-12.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..exceptions import URDFError
from ..jit import njit

Array = NDArray[np.float64]

REVOLUTE, PRISMATIC = 0, 1
_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


class ChainModel(NamedTuple):
    """The joints' constants of a Pinocchio model of 1-DoF joints (joint 0 the universe).

    Attributes:
        parent: (nj,) each joint's parent joint. kind: (nj,) REVOLUTE or PRISMATIC.
        rotation, translation: (nj, 3, 3), (nj, 3) each joint's placement in its parent [m].
        axis: (nj, 3) the joint's axis in its own frame. q_index: (nj,) its coordinate in q_full.
        aligned: (nj,) 1 where the placement's rotation is the identity (the segments of a beam:
            the product with it skipped).
    """

    parent: NDArray[np.int64]
    kind: NDArray[np.int64]
    rotation: Array
    translation: Array
    axis: Array
    q_index: NDArray[np.int64]
    aligned: NDArray[np.int64]


def chain_model(model: Any) -> ChainModel:
    """The :class:`ChainModel` of a Pinocchio ``model`` whose joints are revolute or prismatic
    (:class:`RobotModelError` naming a joint of another kind)."""
    nj = model.njoints
    parent = np.zeros(nj, dtype=np.int64)
    kind = np.zeros(nj, dtype=np.int64)
    rotation = np.tile(np.eye(3), (nj, 1, 1))
    translation = np.zeros((nj, 3))
    axis = np.zeros((nj, 3))
    index = np.zeros(nj, dtype=np.int64)
    for i in range(1, nj):
        joint = model.joints[i]
        name = joint.shortname()
        if name.startswith("JointModelR") and not name.startswith("JointModelRUB"):
            kind[i] = REVOLUTE
        elif name.startswith("JointModelP") and not name.startswith("JointModelPlanar"):
            kind[i] = PRISMATIC
        else:
            raise URDFError(
                f"joint {model.names[i]!r} is a {name}: the compiled kinematics take revolute and prismatic joints",
                joint=str(model.names[i]),
            )
        suffix = name[len("JointModelR") :] if kind[i] == REVOLUTE else name[len("JointModelP") :]
        axis[i] = _AXES[suffix] if suffix in _AXES else np.asarray(joint.extract().axis, dtype=float)
        parent[i] = model.parents[i]
        placement = model.jointPlacements[i]
        rotation[i] = placement.rotation
        translation[i] = placement.translation
        index[i] = joint.idx_q
    aligned = np.array([int(np.array_equal(r, np.eye(3))) for r in rotation], dtype=np.int64)
    return ChainModel(parent, kind, rotation, translation, axis, index, aligned)


@njit
def _rotation(axis: Array, angle: float, out: Array) -> None:
    """Rodrigues: the rotation by ``angle`` [rad] about the unit ``axis`` into ``out`` (3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    t = 1.0 - c
    x, y, z = axis[0], axis[1], axis[2]
    out[0, 0] = c + x * x * t
    out[0, 1] = x * y * t - z * s
    out[0, 2] = x * z * t + y * s
    out[1, 0] = y * x * t + z * s
    out[1, 1] = c + y * y * t
    out[1, 2] = y * z * t - x * s
    out[2, 0] = z * x * t - y * s
    out[2, 1] = z * y * t + x * s
    out[2, 2] = c + z * z * t


@njit
def frame_motion(
    chain: ChainModel,
    q_full: Array,
    v_full: Array,
    frame_joint: NDArray[np.int64],
    frame_translation: Array,
    positions: Array,
    velocities: Array,
) -> None:
    """World positions [m] and world-aligned linear velocities [m/s] of frames at many states.

    Args:
        q_full, v_full: (N, nv) segment-joint positions [rad, m] and rates.
        frame_joint: (k,) each frame's parent joint; frame_translation: (k, 3) its origin in
            that joint's frame [m].
        positions, velocities: (k, N, 3) outputs.
    """
    nj = chain.parent.shape[0]
    rot = np.empty((nj, 3, 3))  # oMi rotations
    pos = np.empty((nj, 3))  # oMi translations
    world_axis = np.zeros((nj, 3))
    joint_rot = np.empty((3, 3))
    tmp = np.empty((3, 3))
    pf = np.empty(3)
    rot[0] = 0.0
    pos[0] = 0.0
    for r in range(3):
        rot[0, r, r] = 1.0  # the universe: the identity
    for sample in range(q_full.shape[0]):
        for i in range(1, nj):
            p = chain.parent[i]
            # parent * placement
            for r in range(3):
                pos[i, r] = (
                    pos[p, r]
                    + rot[p, r, 0] * chain.translation[i, 0]
                    + rot[p, r, 1] * chain.translation[i, 1]
                    + rot[p, r, 2] * chain.translation[i, 2]
                )
            if chain.aligned[i]:
                for r in range(3):
                    for c in range(3):
                        tmp[r, c] = rot[p, r, c]
            else:
                for r in range(3):
                    for c in range(3):
                        tmp[r, c] = (
                            rot[p, r, 0] * chain.rotation[i, 0, c]
                            + rot[p, r, 1] * chain.rotation[i, 1, c]
                            + rot[p, r, 2] * chain.rotation[i, 2, c]
                        )
            value = q_full[sample, chain.q_index[i]]
            if chain.kind[i] == 0:  # revolute: * R(axis, q)
                _rotation(chain.axis[i], value, joint_rot)
                for r in range(3):
                    for c in range(3):
                        s = 0.0
                        for k in range(3):
                            s += tmp[r, k] * joint_rot[k, c]
                        rot[i, r, c] = s
            else:  # prismatic: * translation(axis q)
                for r in range(3):
                    for c in range(3):
                        rot[i, r, c] = tmp[r, c]
                    pos[i, r] += (
                        tmp[r, 0] * chain.axis[i, 0] + tmp[r, 1] * chain.axis[i, 1] + tmp[r, 2] * chain.axis[i, 2]
                    ) * value
            for r in range(3):
                world_axis[i, r] = (
                    rot[i, r, 0] * chain.axis[i, 0] + rot[i, r, 1] * chain.axis[i, 1] + rot[i, r, 2] * chain.axis[i, 2]
                )
        for f in range(frame_joint.shape[0]):
            j = frame_joint[f]
            for r in range(3):
                acc = pos[j, r]
                for c in range(3):
                    acc += rot[j, r, c] * frame_translation[f, c]
                pf[r] = acc
                positions[f, sample, r] = acc
            vx = 0.0
            vy = 0.0
            vz = 0.0
            while j > 0:
                rate = v_full[sample, chain.q_index[j]]
                a = world_axis[j]
                if chain.kind[j] == 0:
                    dx, dy, dz = pf[0] - pos[j, 0], pf[1] - pos[j, 1], pf[2] - pos[j, 2]
                    vx += rate * (a[1] * dz - a[2] * dy)
                    vy += rate * (a[2] * dx - a[0] * dz)
                    vz += rate * (a[0] * dy - a[1] * dx)
                else:
                    vx += rate * a[0]
                    vy += rate * a[1]
                    vz += rate * a[2]
                j = chain.parent[j]
            velocities[f, sample, 0] = vx
            velocities[f, sample, 1] = vy
            velocities[f, sample, 2] = vz
