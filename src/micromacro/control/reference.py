"""The rigid reference the macro arm is driven along (docs/method.md, "Rigid reference and sag correction").

The micro joints keep fixed relative angles, away from singularity; the macro joint angles are
chosen so that the end-effector lies on the path. Under gravity the reference is corrected for
the static sag of the nominal flexible model: the macro angles are those for which the flexible
arm, at its elastic static equilibrium with the joints locked, puts the end-effector on the
path (uncorrected, the macro arm sags farther than the micro arm reaches and no equilibrium
exists). The reference is solved on a time grid and interpolated by cubic splines, which also
give its velocity and acceleration.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline

from ..exceptions import ControlError, PathError
from ..model.robot import FlexibleRobot
from .paths import Path

Array = NDArray[np.float64]


@dataclass
class RigidReference:
    """q_r(t) for the rigid joints [rad] with its derivatives, and the nominal sag e_r(t).

    Attributes:
        times: grid [s], shape (N,).
        joints: rigid joint angles on the grid [rad], shape (N, n_rigid).
        elastic: nominal static elastic coordinates on the grid, shape (N, n_elastic).
        macro: indices of the macro joints among the rigid joints.
        micro_angles: the fixed micro joint angles [rad].
        sag_corrected: whether the static sag was taken into account.
    """

    times: Array
    joints: Array
    elastic: Array
    macro: list[int]
    micro: list[int]
    micro_angles: Array
    sag_corrected: bool

    def __post_init__(self) -> None:
        self._spline = CubicSpline(self.times, self.joints, bc_type="clamped", axis=0)
        self._d1 = self._spline.derivative(1)
        self._d2 = self._spline.derivative(2)
        self._t0, self._t1 = float(self.times[0]), float(self.times[-1])

    @property
    def spline(self) -> CubicSpline:
        """q_r(t) as scipy's clamped cubic spline through the grid (``x`` the knots [s], ``c`` the
        coefficients, shape (4, N - 1, n_rigid)); valid on the grid, at rest outside it."""
        return self._spline

    def __call__(self, t: float) -> tuple[Array, Array, Array]:
        """(q_r, q_r', q_r'') at ``t`` [s], each shape (n_rigid,); at rest outside the grid."""
        if t <= self._t0:
            return self.joints[0].copy(), np.zeros(self.joints.shape[1]), np.zeros(self.joints.shape[1])
        if t >= self._t1:
            return self.joints[-1].copy(), np.zeros(self.joints.shape[1]), np.zeros(self.joints.shape[1])
        return self._spline(t), self._d1(t), self._d2(t)

    def joint_angles(self, times: Array) -> Array:
        """q_r at each of ``times`` [s], shape (len(times), n_rigid): one spline evaluation (the
        grid's end values outside it, as :meth:`__call__`)."""
        return self._spline(np.clip(np.asarray(times, dtype=float), self._t0, self._t1))

    def configuration(self, t: float) -> Array:
        """The nominal flexible configuration [theta_r; e_r] at ``t`` (grid-interpolated)."""
        th = self(t)[0]
        e = np.array([np.interp(t, self.times, col) for col in self.elastic.T]) if self.elastic.size else np.zeros(0)
        return np.concatenate([th, e])


def solve_reference(
    robot: FlexibleRobot,
    path: Path,
    macro: list[int],
    micro: list[int],
    micro_angles: Array,
    *,
    axes: tuple[int, ...] = (0, 1),
    sag_correction: bool | None = None,
    grid: int = 200,
    initial_guess: Array | None = None,
) -> RigidReference:
    """Solve the rigid reference on ``grid + 1`` points of [0, motion_time].

    Args:
        robot: the controller's nominal flexible robot.
        path: the desired end-effector path.
        macro, micro: indices (among the rigid joints) of the macro and micro joints.
        micro_angles: fixed relative angles of the micro joints [rad].
        axes: world axes constrained by the path (p = len(axes)).
        sag_correction: correct for the nominal static sag; default: when gravity is on.
        grid: number of grid intervals.
        initial_guess: macro joint angles [rad] to start the first solve from.
    """
    if len(macro) != len(axes):
        raise PathError(
            f"the rigid reference needs as many macro joints as constrained axes ({len(axes)}), got {len(macro)}"
        )
    sag = robot.gravity_enabled and robot.n_elastic > 0 if sag_correction is None else sag_correction
    times = np.linspace(0.0, path.motion_time, grid + 1)
    n = robot.n_rigid
    th = np.zeros(n)
    th[micro] = micro_angles
    guess = (
        np.asarray(initial_guess, dtype=float)
        if initial_guess is not None
        else _initial_guess(robot, path, macro, micro_angles, micro, axes)
    )
    th[macro] = guess
    joints = np.zeros((len(times), n))
    elastic = np.zeros((len(times), robot.n_elastic))
    for k, t in enumerate(times):
        target = path.position(float(t))[list(axes)]
        th, e = _solve_point(robot, th, macro, target, axes, sag, float(t))
        joints[k], elastic[k] = th, e
    return RigidReference(times, joints, elastic, list(macro), list(micro), np.asarray(micro_angles, float), sag)


def _configuration(robot: FlexibleRobot, th: Array, sag: bool, e0: Array | None = None) -> Array:
    """[th; e]: e the static sag at th (started from e0, the sag of a nearby configuration), or 0."""
    q = np.concatenate([th, np.zeros(robot.n_elastic) if e0 is None else e0])
    return robot.static_equilibrium(q, warm=e0 is not None) if sag else q


def _solve_point(
    robot: FlexibleRobot,
    th: Array,
    macro: list[int],
    target: Array,
    axes: tuple[int, ...],
    sag: bool,
    t: float,
) -> tuple[Array, Array]:
    ax = list(axes)
    th = th.copy()
    e = None
    for _ in range(60):
        q = _configuration(robot, th, sag, e)
        e = q[robot.n_rigid :]
        r = robot.end_effector_position(q)[ax] - target
        if np.linalg.norm(r) < 1e-12:
            return th, e
        jac = np.empty((len(ax), len(macro)))
        for i, j in enumerate(macro):
            d = th.copy()
            d[j] += 1e-7
            jac[:, i] = (robot.end_effector_position(_configuration(robot, d, sag, e))[ax] - r - target) / 1e-7
        try:
            step = np.linalg.solve(jac, r)
        except np.linalg.LinAlgError:
            step = np.linalg.lstsq(jac, r, rcond=None)[0]
        th[macro] -= np.clip(step, -0.3, 0.3)
    raise PathError(
        f"the path point {np.round(target, 4).tolist()} m at t = {t:.3f} s is outside the workspace of the macro arm "
        f"with the micro joints held at their reference angles (residual {np.linalg.norm(r):.3g} m): in a scenario, "
        "bring the path within reach ([path] radius, centre, theta_f_deg, start or end, or relative = true), or "
        "change the micro posture ([controller] micro_angles_deg) or the end-effector ([nominal] end_effector); "
        "`micromacro check FILE` says which and by how much, before any run",
        time=t,
    )


def _initial_guess(
    robot: FlexibleRobot,
    path: Path,
    macro: list[int],
    micro_angles: Array,
    micro: list[int],
    axes: tuple[int, ...],
) -> Array:
    """Macro angles pointing the arm at the first path point, with a small elbow bend."""
    p0 = path.position(0.0)
    ang = float(np.arctan2(p0[axes[1]], p0[axes[0]])) if len(axes) > 1 else 0.0  # one axis: no direction
    guess = np.zeros(len(macro))
    guess[0] = ang - 0.3
    if len(macro) > 1:
        guess[1:] = 0.6 / (len(macro) - 1)
    return guess


def micro_reach(robot: FlexibleRobot, micro: list[int]) -> float:
    """The micro arm's reach [m]: the sum of its link lengths, from each micro joint (indices
    among the rigid joints) to the next and from the last to the end-effector (rigid model at zero
    angles)."""
    rigid = robot.rigid()
    q0 = rigid.neutral()
    names = [robot.rigid_joints[i] for i in sorted(micro)]
    points = [rigid.end_effector_position(q0, frame=n) for n in names] + [rigid.end_effector_position(q0)]
    return float(sum(np.linalg.norm(b - a) for a, b in itertools.pairwise(points)))


def scan_micro_angles(
    robot: FlexibleRobot,
    micro: list[int],
    start: Array,
    axes: tuple[int, ...],
    points: int = 13,
) -> tuple[Array, float]:
    """The micro arm's reference posture with the best reach margin, found by a scan: (angles
    [rad], margin [-]).

    Each micro joint takes ``points`` values across 5-95 % of its limits ([-pi, pi] when it has
    none), the other joints stay at ``start`` (rigid model). The margin of a posture is the
    smaller of the reach margin ``1 - d / reach`` (d: distance from the micro arm's base to the
    end-effector on the constrained axes, reach: :func:`micro_reach`) and the singularity margin
    ``sigma_min(J) / reach`` (J: the end-effector Jacobian on those axes, micro joint columns
    [m/rad]): both are 0 at the edge of the micro arm's workspace, where it can no longer move the
    end-effector in every constrained direction.
    """
    rigid = robot.rigid()
    reach = micro_reach(robot, micro)
    if reach <= 0.0:
        raise PathError("the micro arm has no length (its joints and the end-effector coincide): set micro_angles")
    limits = list(robot.joint_limits().values())
    grids = []
    for i in micro:
        limit = limits[i]
        lo, hi = limit if limit is not None else (-np.pi, np.pi)
        grids.append(np.linspace(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo), points))
    base = robot.rigid_joints[min(micro)]
    ax = list(axes)
    best, best_margin = None, -np.inf
    q = np.asarray(start[: robot.n_rigid], dtype=float).copy()
    for combo in np.stack(np.meshgrid(*grids, indexing="ij"), axis=-1).reshape(-1, len(micro)):
        q[micro] = combo
        d = np.linalg.norm((rigid.end_effector_position(q) - rigid.end_effector_position(q, frame=base))[ax])
        jac = rigid.end_effector_jacobian(q)[np.ix_(ax, micro)]
        margin = min(1.0 - d / reach, float(np.linalg.svd(jac, compute_uv=False)[-1]) / reach)
        if margin > best_margin:
            best, best_margin = combo.copy(), margin
    if best is None or best_margin <= 1e-6:
        raise ControlError(
            f"no posture of the micro joints {', '.join(robot.rigid_joints[i] for i in micro)} moves the "
            f"end-effector {robot.end_effector_frame!r} in every constrained direction (best margin "
            f"{best_margin:.3g}): the end-effector lies on a micro joint's axis, the micro joints' axes meet "
            "in one point (a spherical wrist moves a point on a sphere only) or the micro arm is too short; "
            "set end_effector (a frame, or a new frame on a link with an offset), constraint_joints or micro_angles"
        )
    return np.asarray(best, dtype=float), float(best_margin)
