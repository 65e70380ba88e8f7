"""The compiled forward kinematics of the segment chain (micromacro.model.kinematics) against
Pinocchio's: every frame's world position and world-aligned linear velocity to 1e-12, on the
paper's planar arm (flexible), the spin-up beam and spatial stock arms (a flexified UR5, the
Panda with its prismatic fingers unlocked)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import micromacro as mm
from micromacro.model.kinematics import chain_model, frame_motion
from micromacro.simulation.collect import record_frames

ROBOTS = {
    "paper arm": lambda: mm.load_robot("models/micro_macro_4link.urdf"),
    "paper arm, converged": lambda: mm.load_robot("models/micro_macro_4link.urdf").converged(),
    "spin-up beam": lambda: mm.load_robot("models/spinup_beam.urdf", gravity=False),
    "ur5 flex": lambda: mm.load_robot("models/ur5_flex.urdf"),
    "panda, fingers free": lambda: mm.load_robot("models/panda_flex.urdf", lock_grippers=False),
}


@pytest.mark.parametrize("name", list(ROBOTS))
def test_every_frame_as_pinocchio_computes_it(name):
    robot = ROBOTS[name]()
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(7)
    q = rng.normal(size=(6, robot.nq)) * 0.4
    v = rng.normal(size=(6, robot.nq))
    q_full, v_full = q @ robot.projection.T, v @ robot.projection.T
    ids = np.arange(model.nframes)
    joints = np.array([model.frames[int(f)].parentJoint for f in ids], dtype=np.int64)
    offsets = np.array([model.frames[int(f)].placement.translation for f in ids])
    pos, vel = np.zeros((len(ids), len(q), 3)), np.zeros((len(ids), len(q), 3))
    frame_motion(
        chain_model(model), np.ascontiguousarray(q_full), np.ascontiguousarray(v_full), joints, offsets, pos, vel
    )
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    for s in range(len(q)):
        pin.forwardKinematics(model, data, q_full[s], v_full[s])
        for f in ids:
            ref_p = pin.updateFramePlacement(model, data, int(f)).translation
            ref_v = pin.getFrameVelocity(model, data, int(f), lwa).linear
            scale = 1.0 + np.abs(ref_p).max()
            assert np.abs(pos[f, s] - ref_p).max() < 1e-12 * scale, model.frames[int(f)].name
            assert np.abs(vel[f, s] - ref_v).max() < 1e-12 * (1.0 + np.abs(ref_v).max()), model.frames[int(f)].name


def test_record_frames_is_the_robots_own_frame_position():
    robot = mm.load_robot("models/micro_macro_4link.urdf")
    q = np.random.default_rng(3).normal(size=(4, robot.nq)) * 0.3
    pos, vel = record_frames(robot, q, np.zeros_like(q), ["payload", "end_effector"])
    for s in range(len(q)):
        np.testing.assert_allclose(pos["payload"][s], robot.end_effector_position(q[s], frame="payload"), atol=1e-13)
        assert np.abs(vel["end_effector"][s]).max() == 0.0
