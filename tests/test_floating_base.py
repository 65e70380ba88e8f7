"""The arm on a floating base (issue 27): physics against independent references.

Momentum and the centre of mass come from Pinocchio's centroidal functions on the expanded
segment model (not from the library's M = P^T M_full P); the generalised Jacobian of Umetani and
Yoshida is built here from the centroidal momentum map.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import micromacro as mm
from micromacro.control.floating import generalised_jacobian
from micromacro.exceptions import ParameterError, ScenarioError
from micromacro.model.robot import load_robot
from micromacro.studies.scenarios import Scenario, models_dir

URDF = str(models_dir() / "micro_macro_4link.urdf")
BASE = {"base": "free-floating", "base_mass": 100.0, "base_inertia": 20.0}  # [kg], [kg m^2]
PLANAR = [0, 1, 5]  # rows of the centroidal momentum of a planar motion: x, y linear, z angular


def _momentum(robot: mm.FlexibleRobot, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(planar centroidal momentum [kg m/s, kg m^2/s] (3,), centre of mass [m] (3,)) from Pinocchio."""
    model, data = robot.model, robot.model.createData()
    qf, vf = robot.projection @ q, robot.projection @ v
    h = pin.computeCentroidalMomentum(model, data, qf, vf)
    return np.concatenate([h.linear, h.angular])[PLANAR], data.com[0].copy()


def _momentum_scale(robot: mm.FlexibleRobot, q: np.ndarray, v: np.ndarray) -> float:
    """sum_i m_i |v_i| over the segment bodies [kg m/s]: the size of the momenta that cancel."""
    model, data = robot.model, robot.model.createData()
    pin.forwardKinematics(model, data, robot.projection @ q, robot.projection @ v)
    total = 0.0
    for i in range(1, model.njoints):
        com = model.inertias[i].lever
        vel = data.v[i].linear + np.cross(data.v[i].angular, com)
        total += model.inertias[i].mass * float(np.linalg.norm(vel))
    return total


def _generalised_jacobian_from_momentum(robot: mm.FlexibleRobot, q: np.ndarray) -> np.ndarray:
    """J* (2, n_arm) [m/rad]: the end-effector velocity per arm joint rate with zero momentum,
    from Pinocchio's centroidal map A (h = A v = 0 gives the base rates) and the frame Jacobian."""
    model, data = robot.model, robot.model.createData()
    qf = robot.projection @ q
    a = pin.computeCentroidalMap(model, data, qf)[PLANAR] @ robot.projection  # (3, nq)
    pin.computeJointJacobians(model, data, qf)
    pin.updateFramePlacements(model, data)
    jac = pin.getFrameJacobian(model, data, robot.end_effector_frame_id, pin.LOCAL_WORLD_ALIGNED)[:2]
    jac = jac @ robot.projection
    b, j = [0, 1, 2], list(range(3, robot.nq))
    base_rates = -np.linalg.solve(a[:, b], a[:, j])
    return jac[:, j] + jac[:, b] @ base_rates


class TestFreeDrift:
    """Internal torques only (the controller acting), no gravity: momentum and the centre of mass."""

    @pytest.fixture(scope="class")
    @classmethod
    def run(cls) -> tuple[mm.FlexibleRobot, object]:
        s = Scenario.load("space-fig3a")
        plant, _, ctrl = s.build()
        res = mm.simulate(
            plant, ctrl, t_final=2.5, rtol=1e-9, atol=(1e-11, 1e-11), output_dt=0.05, max_evaluations=400_000
        )
        return plant, res

    def test_momentum_conserved(self, run: tuple[mm.FlexibleRobot, object]) -> None:
        plant, res = run
        scale = max(_momentum_scale(plant, q, v) for q, v in zip(res.q, res.v, strict=True))  # type: ignore[attr-defined]
        assert scale > 10.0  # the arm moves: tens of kg m/s cancel
        worst = max(float(np.abs(_momentum(plant, q, v)[0]).max()) for q, v in zip(res.q, res.v, strict=True))  # type: ignore[attr-defined]
        assert worst / scale < 1e-9

    def test_centre_of_mass_fixed(self, run: tuple[mm.FlexibleRobot, object]) -> None:
        plant, res = run
        coms = np.array([_momentum(plant, q, np.zeros(plant.nq))[1] for q in res.q])  # type: ignore[attr-defined]
        assert np.abs(coms - coms[0]).max() < 1e-9
        assert np.abs(res.q[:, :2] - res.q[0, :2]).max() > 0.05  # type: ignore[attr-defined]  # the base did move

    def test_path_tracked_in_the_inertial_frame(self, run: tuple[mm.FlexibleRobot, object]) -> None:
        _, res = run
        assert np.abs(res.ee - res.desired).max() < 5e-3  # type: ignore[attr-defined]  # [m] fig3a's order


class TestRigidLimit:
    """The rigid arm on a free-floating base: the end-effector velocity is J* theta'."""

    @pytest.fixture(scope="class")
    @classmethod
    def rigid(cls) -> mm.FlexibleRobot:
        return load_robot(URDF, gravity=False, rigid=True, **BASE)

    @pytest.mark.parametrize("seed", [0, 1, 2])
    def test_library_jacobian_matches_momentum(self, rigid: mm.FlexibleRobot, seed: int) -> None:
        rng = np.random.default_rng(seed)
        q = np.concatenate([rng.normal(size=3), rng.uniform(-1.5, 1.5, size=4)])
        expected = _generalised_jacobian_from_momentum(rigid, q)
        got = generalised_jacobian(rigid, q, [0, 1, 2], [3, 4, 5, 6], [0, 1])
        assert np.abs(got - expected).max() < 1e-9 * max(1.0, np.abs(expected).max())

    def test_simulated_velocity_is_generalised_jacobian_times_rates(self, rigid: mm.FlexibleRobot) -> None:
        times = np.array([0.0, 0.5, 1.0])
        torques = np.array([[5.0, -3.0, 1.0, 0.5], [-4.0, 2.0, -1.0, 0.2], [0.0, 0.0, 0.0, 0.0]])  # [N m]
        x0 = np.zeros(2 * rigid.nq)
        x0[3:7] = (-0.2, 0.4, -1.22, 1.92)
        res = mm.simulate(
            rigid, mm.OpenLoopTorques(rigid, times, torques), t_final=1.0, x0=x0, rtol=1e-12, atol=(1e-13, 1e-13)
        )
        worst, scale = 0.0, 0.0
        for q, v in zip(res.q, res.v, strict=True):
            ee_velocity = (rigid.end_effector_jacobian(q) @ v)[:2]
            predicted = _generalised_jacobian_from_momentum(rigid, q) @ v[3:]
            worst = max(worst, float(np.abs(ee_velocity - predicted).max()))
            scale = max(scale, float(np.abs(ee_velocity).max()))
        assert scale > 0.1
        assert worst < 1e-9 * max(1.0, scale)


class TestStiffLimit:
    """EI -> infinity: the flexible arm on a free-floating base, its links' EI scaled by 1e6 and
    1e8 (``with_parameters``), moves as the rigid arm: its simulated end-effector velocity equals
    the rigid arm's J* (from the rigid model's centroidal map) at the run's joint angles times the
    run's joint rates. The residual is the elastic motion, ~1/EI under smooth torques (a torque
    step would ring the modes at ~sqrt(EI) with rates ~1/sqrt(EI)): measured 3.4e-8 and 3.4e-10
    relative (peak |p_ee'| 2.1 m/s)."""

    SCALES = (1e6, 1e8)  # [-] the factors on EI

    @pytest.fixture(scope="class")
    @classmethod
    def residuals(cls) -> dict[float, tuple[float, float]]:
        rigid = load_robot(URDF, gravity=False, rigid=True, **BASE)
        flexible = load_robot(URDF, gravity=False, **BASE)
        times = np.linspace(0.0, 1.0, 201)  # [s]
        ramp = (np.sin(np.pi * times) ** 2 * np.cos(2.0 * np.pi * times))[:, None]  # from 0: no step
        torques = ramp * np.array([50.0, -30.0, 10.0, 5.0])  # [N m]
        out: dict[float, tuple[float, float]] = {}
        for scale in cls.SCALES:
            stiff = flexible.with_parameters(EI={k: link.EI * scale for k, link in flexible.flexible.items()})
            x0 = np.zeros(2 * stiff.nq)
            x0[3:7] = (-0.2, 0.4, -1.22, 1.92)  # [rad] at rest, undeflected (the torques start at 0)
            res = mm.simulate(stiff, mm.OpenLoopTorques(stiff, times, torques), t_final=1.0, x0=x0, rtol=1e-12,
                              atol=(1e-13, 1e-13), output_dt=0.02, max_evaluations=1_000_000)  # fmt: skip
            nr = stiff.n_rigid
            worst, peak = 0.0, 0.0
            for q, v in zip(res.q, res.v, strict=True):
                ee_velocity = (stiff.end_effector_jacobian(q) @ v)[:2]
                predicted = _generalised_jacobian_from_momentum(rigid, q[:nr]) @ v[3:nr]
                worst = max(worst, float(np.abs(ee_velocity - predicted).max()))
                peak = max(peak, float(np.abs(ee_velocity).max()))
            out[scale] = (worst, peak)
        return out

    def test_velocity_is_rigid_generalised_jacobian_times_rates(
        self, residuals: dict[float, tuple[float, float]]
    ) -> None:
        worst, peak = residuals[1e8]
        assert peak > 1.0  # [m/s] the arm really moves
        assert worst < 1e-9 * peak

    def test_residual_falls_as_one_over_EI(self, residuals: dict[float, tuple[float, float]]) -> None:
        ratio = residuals[1e6][0] / residuals[1e8][0]
        assert 50.0 < ratio < 200.0  # 100 for a residual ~1/EI


def test_heavy_base_reproduces_fixed_base(paper_outcome) -> None:
    """A base of 1e9 kg and 1e9 kg m^2 gives fig3a's metrics to 1e-6 relative."""
    from micromacro.studies.scenarios import run

    fixed = paper_outcome("fig3a")  # run("fig3a"), once per test session
    data = dict(Scenario.load("fig3a").data)
    data["name"] = "fig3a-heavy-base"
    data["nominal"] = {**data["nominal"], "base": "free-floating", "base_mass": 1e9, "base_inertia": 1e9}  # type: ignore[dict-item]
    heavy = run(Scenario("fig3a-heavy-base", data, models_dir() / "fig3a.toml"))
    assert str(fixed.status) == str(heavy.status) == "ok"
    for key in ("peak_error_m", "peak_macro_deviation_m", "max_reach_fraction"):
        a, b = float(fixed.summary[key]), float(heavy.summary[key])
        assert abs(a - b) <= 1e-6 * abs(a), key
    # the final error at rest is the integrator's zero (1e-11..1e-15 m) in both: compared absolutely
    assert abs(float(fixed.summary["final_error_m"]) - float(heavy.summary["final_error_m"])) < 1e-9


class TestFreeFlyingAll:
    """A free-flying base with ``base_actuators = "all"`` (thrusters and reaction wheels on the
    planar base): its coordinates are U actuators, and the macro law holds it at its start."""

    @staticmethod
    def _scenario() -> Scenario:
        data = dict(Scenario.load("space-nominal").data)
        data["nominal"] = {**data["nominal"], "base": "free-flying", "base_actuators": "all"}  # type: ignore[dict-item]
        return Scenario("space-nominal-all", data, models_dir() / "space-nominal.toml")

    def test_base_coordinates_are_columns_of_B(self) -> None:
        robot = load_robot(URDF, gravity=False, base="free-flying", base_actuators="all", base_mass=100.0,
                           base_inertia=20.0)  # fmt: skip
        assert robot.actuator_names == ["base_x", "base_y", "base_theta", "joint1", "joint2", "joint3", "joint4"]
        b = robot.actuation_matrix
        assert b.shape == (robot.nq, 7)
        np.testing.assert_array_equal(b[: robot.n_rigid], np.eye(robot.n_rigid))  # one actuator per coordinate
        assert not np.any(b[robot.n_rigid :])  # none on the elastic coordinates
        named = load_robot(URDF, gravity=False, base="free-flying", base_actuators="base_theta", base_mass=100.0,
                           base_inertia=20.0)  # fmt: skip
        assert named.actuator_names[0] == "base_theta"  # one name as a string: that coordinate alone

    @pytest.fixture(scope="class")
    @classmethod
    def held(cls) -> dict[float, np.ndarray]:
        """The base's peak |q_base - q_base(0)| (3,) [m, m, rad] on the exact model (the plant is
        the controller's model) over the motion and 1 s after, with EI scaled by 1 and 1e4."""
        _, nominal, ctrl = cls._scenario().build()
        out: dict[float, np.ndarray] = {}
        for scale in (1.0, 1e4):
            robot = nominal.with_parameters(EI={k: link.EI * scale for k, link in nominal.flexible.items()})
            c = ctrl if scale == 1.0 else mm.ConstraintController(robot, ctrl.path, ctrl.config)
            res = mm.simulate(robot, c, t_final=ctrl.path.motion_time + 1.0, output_dt=0.01, rtol=1e-9,
                              atol=(1e-11, 1e-9))  # fmt: skip
            assert np.abs(res.ee - res.desired).max() < 1e-6  # [m] the path tracked (exact model)
            out[scale] = np.abs(res.q[:, :3] - res.q[0, :3]).max(axis=0)
        return out

    def test_attitude_held_exactly(self, held: dict[float, np.ndarray]) -> None:
        """joint1 sits at the base's origin, so base_theta's row minus joint1's is the base's own
        I_b theta'' = tau_theta - tau_1 in the plant and in the rigid model alike: the macro PD's
        error obeys e'' + kd e' + kp e = 0 from e = 0 (measured 5e-18 rad)."""
        assert held[1.0][2] < 1e-12

    def test_position_held_within_the_elastic_motion(self, held: dict[float, np.ndarray]) -> None:
        """The macro law is the rigid model's computed torque: the links' elastic motion is its
        only disturbance, so the base's position error is mm (3.3 mm measured) and falls as 1/EI
        (2.6e-7 m with EI x 1e4)."""
        assert held[1.0][:2].max() < 1e-2  # [m]
        assert held[1e4][:2].max() < 1e-6  # [m]
        assert held[1.0][:2].max() / held[1e4][:2].max() > 1e3  # ~1e4: the residual ~1/EI

    @pytest.mark.parametrize("actuators", [["base_z"], "thrusters", ["base_theta", "base_phi"]])
    def test_unknown_base_actuator_is_one_line(self, actuators: object) -> None:
        with pytest.raises(ParameterError, match="not a base coordinate; this base's: base_x, base_y, base_theta") as e:
            load_robot(URDF, gravity=False, base="free-flying", base_actuators=actuators, base_mass=100.0,  # type: ignore[arg-type]
                       base_inertia=20.0)  # fmt: skip
        assert "\n" not in str(e.value)
        data = dict(Scenario.load("space-fig3a-flying").data)
        data["nominal"] = {**data["nominal"], "base_actuators": actuators}  # type: ignore[dict-item]
        with pytest.raises(ScenarioError, match=r"\[nominal\].*not a base coordinate") as e2:
            Scenario("x", data, models_dir() / "space-fig3a-flying.toml").preflight()
        assert "\n" not in str(e2.value)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"base": "free-floating", "base_mass": 0.0, "base_inertia": 20.0, "gravity": False}, "base_mass must be > 0"),
        ({"base": "free-floating", "base_mass": 100.0, "base_inertia": -1.0, "gravity": False}, "base_inertia"),
        ({"base": "free-floating", "base_mass": 100.0, "base_inertia": [1.0, 1.0, 3.0], "gravity": False}, "triangle"),
        ({"base": "free-floating", "gravity": False}, "needs a mass"),
        ({"base": "free-flying", "base_mass": 100.0, "base_inertia": 20.0, "gravity": False}, "needs base_actuators"),
        ({"base": "free-floating", "base_mass": 100.0, "base_inertia": 20.0}, "the whole arm falls"),
        ({"base": "floating"}, "'fixed', 'free-floating', 'free-flying'"),
    ],
)
def test_bad_base_is_one_line(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ParameterError, match=match) as info:
        load_robot(URDF, **kwargs)  # type: ignore[arg-type]
    assert "\n" not in str(info.value)


def test_falling_when_asked() -> None:
    robot = load_robot(URDF, falling=True, **BASE)  # type: ignore[arg-type]
    g = robot.gravity_vector(robot.neutral())
    assert g[1] == pytest.approx(145.0 * 9.81)  # [N] the whole 145 kg on base_y


def test_plant_base_must_match() -> None:
    data = dict(Scenario.load("space-fig3a").data)
    data["plant"] = {**data["plant"], "base": "fixed"}  # type: ignore[dict-item]
    with pytest.raises(ScenarioError, match="differs from the controller's model"):
        Scenario("space-fig3a", data, models_dir() / "space-fig3a.toml").preflight()


def test_exact_model_error_follows_designed_dynamics_on_a_floating_base() -> None:
    """space-nominal (the plant is the controller's model, the base free-floating, no gravity)
    started off the path at rest: delta(t) equals the closed-form solution of (14) to 1e-6 m
    during and after the motion while the base drifts, as on a fixed base (tests/test_control.py)."""
    from test_control import closed_form

    plant, _, ctrl = Scenario.load("space-nominal").build()
    names = plant.coordinate_names
    q0 = ctrl.reference.configuration(0.0).copy()
    q0[names.index("joint3")] += 0.03  # [rad] the end-effector starts ~1 cm off the path
    q0[names.index("joint4")] -= 0.02
    x0 = np.concatenate([q0, np.zeros(plant.nq)])
    res = mm.simulate(plant, ctrl, t_final=ctrl.path.motion_time + 1.0, x0=x0, rtol=1e-9, atol=(1e-11, 1e-8),
                      output_dt=0.02)  # fmt: skip
    d0 = res.delta[0]
    assert np.linalg.norm(d0) > 5e-3  # really off the path [m]
    gains = ctrl.gains
    expected = closed_form(res.t, d0, res.ddelta[0], gains.kp, gains.kv)
    assert np.abs(res.delta - expected).max() < 1e-6
    base = res.q[:, [names.index("base_x"), names.index("base_y")]]
    assert np.abs(base - base[0]).max() > 0.05  # [m] while the base really drifts


def test_the_viewer_draws_the_base_where_the_run_has_it() -> None:
    """The viewer's placements (Pinocchio's forward kinematics of the expanded model) put the base
    link at the run's base coordinates: the base moves in the animation as it drifts."""
    from micromacro.viz.animation import drawn_configurations, placements

    plant, _, ctrl = Scenario.load("space-fig3a").build()
    res = mm.simulate(plant, ctrl, t_final=1.0, output_dt=0.1)
    names = plant.coordinate_names
    drawn = drawn_configurations(plant, res.q, 5.0)  # the deflection magnified, the base not
    pose = placements(plant, drawn, ["base"])[:, 0]
    bx, by, bt = (res.q[:, names.index(k)] for k in ("base_x", "base_y", "base_theta"))
    np.testing.assert_allclose(pose[:, 0, 3], bx, atol=1e-12)
    np.testing.assert_allclose(pose[:, 1, 3], by, atol=1e-12)
    np.testing.assert_allclose(np.arctan2(pose[:, 1, 0], pose[:, 0, 0]), bt, atol=1e-12)
    assert np.hypot(bx - bx[0], by - by[0]).max() > 0.01  # [m] it drifted


class TestBaseInTheURDF:
    """``mm.flexify(..., base=...)`` and ``micromacro flexify --base`` write a ``<floating_base>``
    element; ``load_robot`` reads it (docs/space.md, "The base in the URDF")."""

    DOCS_COMMAND = "micromacro flexify models/micro_macro_4link.urdf --link link1 --EI 1120 --damping 0.02 --base free-floating --base-mass 100 --base-inertia 20 -o space_arm.urdf"  # noqa: E501  (docs/space.md's line, as written)

    @pytest.fixture(scope="class")
    @classmethod
    def written(cls, tmp_path_factory: pytest.TempPathFactory) -> str:
        out = tmp_path_factory.mktemp("base") / "space_arm.urdf"
        mm.flexify(URDF, out, {}, base="free-floating", base_mass=100.0, base_inertia=20.0)
        return str(out)

    def test_the_file_loads_on_its_base(self, written: str) -> None:
        """The file's robot is the one of load_robot's arguments: same base, coordinates and
        mass matrix (at random configurations, to rounding)."""
        carried = load_robot(written, gravity=False)
        given = load_robot(URDF, gravity=False, **BASE)  # type: ignore[arg-type]
        assert carried.base == given.base
        assert carried.coordinate_names == given.coordinate_names
        rng = np.random.default_rng(3)
        for _ in range(3):
            q = rng.normal(size=given.nq) * 0.5
            np.testing.assert_allclose(carried.mass_matrix(q), given.mass_matrix(q), rtol=1e-12, atol=1e-12)

    def test_arguments_override_the_element(self, written: str) -> None:
        heavier = load_robot(written, gravity=False, base_mass=200.0)
        assert heavier.base.kind == "free-floating" and heavier.base.mass == 200.0
        assert heavier.with_parameters(payload_mass=3.0).base == heavier.base  # the copies keep it
        assert heavier.rigid().base == heavier.base
        fixed = load_robot(written, base="fixed")  # gravity allowed: the element is replaced
        assert fixed.base_joints == [] and not fixed.rigid().base.floating
        assert not fixed.with_parameters(payload_mass=3.0).base.floating
        assert not load_robot(written, gravity=False).with_base("fixed").base.floating
        assert "floating_base" not in load_robot(written, gravity=False).expanded_urdf()  # its joints instead

    def test_flexify_base_fixed_removes_it_and_settings_need_a_base(self, written: str, tmp_path: Path) -> None:
        out = f"{tmp_path}/fixed.urdf"
        mm.flexify(written, out, {}, base="fixed")
        assert "floating_base" not in open(out).read()
        assert not load_robot(out).base.floating
        mm.flexify(written, out, {})  # no base given: the source's is kept
        assert load_robot(out, gravity=False).base.floating
        with pytest.raises(ParameterError, match="base_mass given without base") as e:
            mm.flexify(URDF, out, {}, base_mass=100.0)
        assert "\n" not in str(e.value)

    def test_the_command_of_the_docs(self, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
        import shlex

        from conftest import REPO

        from micromacro.cli import main

        monkeypatch.chdir(str(tmp_path))
        Path("models").symlink_to(REPO / "models")
        assert main(shlex.split(self.DOCS_COMMAND)[1:]) == 0
        robot = load_robot("space_arm.urdf", gravity=False)
        assert robot.base.kind == "free-floating" and robot.base.mass == 100.0 and robot.base.inertia == (20.0,)
        assert robot.base_joints == ["base_x", "base_y", "base_theta"]
        flying = [
            *shlex.split(self.DOCS_COMMAND)[1:-2],
            "--base",
            "free-flying",
            "--base-actuators",
            "base_x,base_theta",
        ]
        assert main([*flying, "-o", "flying.urdf"]) == 0
        assert load_robot("flying.urdf", gravity=False).actuator_names[:2] == ["base_x", "base_theta"]

    @pytest.mark.parametrize(
        ("argv", "match"),
        [
            (["--base-mass", "100"], "--base-mass given without --base"),
            (["--base", "free-floating", "--base-mass", "-3"], "base_mass must be > 0"),
            (["--base", "free-flying", "--base-mass", "100", "--base-inertia", "20"], "needs base_actuators"),
            (["--base", "free-floating", "--base-mass", "100", "--base-inertia", "1 1 3"], "triangle"),
        ],
    )
    def test_bad_base_options_are_one_line(
        self, argv: list[str], match: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
    ) -> None:
        from micromacro.cli import main

        assert main(["flexify", URDF, "--link", "link1", "--EI", "1120", *argv, "-o", f"{tmp_path}/x.urdf"]) == 2
        err = capsys.readouterr().err.strip()
        assert match in err and "\n" not in err

    @pytest.mark.parametrize(
        ("element", "match"),
        [
            (
                '<floating_base type="free-floating" mass="-1" inertia="20"/>',
                "<floating_base> of .*base_mass must be > 0",
            ),
            ('<floating_base type="free-floating" mass="heavy"/>', "mass='heavy' is not a number"),
            ('<floating_base type="free-floating" mass="100" density="3"/>', "unknown attribute.*density"),
            ('<floating_base mass="100" inertia="20"/>', "no type attribute"),
            ('<floating_base type="floating" mass="100" inertia="20"/>', "'fixed', 'free-floating', 'free-flying'"),
            ('<floating_base type="free-floating"/><floating_base type="free-floating"/>', "2 <floating_base>"),
        ],
    )
    def test_bad_element_is_one_line(self, element: str, match: str, tmp_path: Path) -> None:
        from micromacro.exceptions import URDFError

        text = open(URDF).read().replace("</robot>", f"{element}\n</robot>")
        path = f"{tmp_path}/bad.urdf"
        with open(path, "w") as f:
            f.write(text)
        with pytest.raises(URDFError, match=match) as e:
            load_robot(path, gravity=False)
        assert "\n" not in str(e.value)


SPATIAL_BASE = {"base": "free-floating", "base_mass": 100.0, "base_inertia": [20.0, 0.5, 0.0, 18.0, 0.0, 15.0]}
# [kg], [kg m^2] (ixx, ixy, ixz, iyy, iyz, izz): a full 3 x 3 tensor


@pytest.mark.parametrize("case", ["panda-flex", "z1-flex"])
def test_spatial_arm_on_a_free_floating_base(case: str) -> None:
    """A shipped spatial arm (exact model, its 3D line) on a free-floating base of 100 kg with a
    full inertia tensor, gravity off: the case runs to ``ok`` with the path error at the
    integrator's level (eq. (14) from zero error), while the base really translates and turns
    (its pitch far from the Euler angles' singularity at +-90 deg) and the six components of
    the momentum (Pinocchio's centroidal momentum) stay zero to 1e-9 of sum m_i |v_i|."""
    from micromacro.studies.scenarios import run

    data = dict(Scenario.load(case).data)
    data["nominal"] = {**data["nominal"], **SPATIAL_BASE, "gravity": False}  # type: ignore[dict-item]
    data["plant"] = {**data["plant"], "gravity": False}  # type: ignore[dict-item]
    scenario = Scenario(f"{case}-space", data, models_dir() / f"{case}.toml")
    outcome = run(scenario)
    assert str(outcome.status) == "ok", outcome.message
    assert float(outcome.summary["peak_error_m"]) < 1e-6  # [m]
    plant, _, ctrl = scenario.build()
    assert plant.base_joints == ["base_x", "base_y", "base_z", "base_yaw", "base_pitch", "base_roll"]
    res = mm.simulate(plant, ctrl, t_final=ctrl.path.motion_time + 1.0, rtol=1e-9, atol=(1e-11, 1e-11),
                      output_dt=0.05, max_evaluations=800_000)  # fmt: skip
    assert np.abs(res.ee - res.desired).max() < 1e-9  # [m]
    base = res.q[:, :6] - res.q[0, :6]
    assert np.abs(base[:, :3]).max() > 1e-3  # [m] the base translates (mm: 100 kg against the arm's few kg)
    assert np.abs(base[:, 3:]).max() > np.radians(0.1)  # [rad] and turns
    assert np.abs(res.q[:, 4]).max() < np.radians(30.0)  # pitch: far from +-90 deg
    model, data_ = plant.model, plant.model.createData()
    worst, scale = 0.0, 0.0
    for q, v in zip(res.q, res.v, strict=True):
        h = pin.computeCentroidalMomentum(model, data_, plant.projection @ q, plant.projection @ v)
        worst = max(worst, float(np.abs(np.concatenate([h.linear, h.angular])).max()))
        scale = max(scale, _momentum_scale(plant, q, v))
    assert scale > 0.1  # [kg m/s] the arm moves
    assert worst < 1e-9 * scale


def test_micromacro_run_space_fig3a_ends_ok(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`micromacro run space-fig3a` (the run to rest, the rest test) ends ok, exit 0, and its
    result records the base's pose."""
    import json

    from micromacro.cli import main

    assert main(["run", "space-fig3a", "--out", str(tmp_path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)["cases"]["space-fig3a"]
    assert summary["status"] == "ok" and summary["peak_error_m"] < 1e-2
    assert (tmp_path / "space-fig3a.npz").is_file()
