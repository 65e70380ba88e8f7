"""The rigid reference of a feasibility check, and what to say when a path leaves the reach:
the nearest reachable point of a path point (Levenberg-Marquardt on the rigid kinematics), how far
out the path goes, and which scenario keys help in which direction
(:func:`~micromacro.studies.feasibility.check_feasibility` raises what :func:`unreachable` returns).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..control.config import ControllerConfig
from ..control.controller import partition_macro_joints
from ..control.paths import ArcPath, LinePath, Path
from ..control.reference import RigidReference, solve_reference
from ..exceptions import MicromacroError, ScenarioError
from ..model.robot import FlexibleRobot
from .scenarios import Scenario

Array = NDArray[np.float64]

REACHED = 1e-9  # [m] a point whose nearest reachable point is closer than this counts as reached
STARTS = 8  # [-] random starts of the nearest-point search (besides the start pose), seeded
LM_ITERATIONS = 80  # [-] Levenberg-Marquardt steps of one nearest-point search
SCAN = 25  # [points] path points searched for the worst one once the path has left the reach


def scenario_error(sc: Scenario, message: str, key: str) -> ScenarioError:
    return ScenarioError(f"{sc.source}: {message}", scenario=str(sc.source), key=key)


def degrees_text(values: Sequence[float] | Array) -> str:
    return "[" + ", ".join(f"{math.degrees(float(v)):.1f}" for v in values) + "]"


def vector_text(v: Array) -> str:
    """A position or a move [m] in 3 significant digits, to 0.1 mm."""
    return "[" + ", ".join(f"{float(x):.3g}" for x in np.round(np.asarray(v, dtype=float), 4) + 0.0) + "]"


class PathPrefix:
    """The first ``motion_time`` [s] of a path (a :class:`Path`): the reference up to a point."""

    def __init__(self, path: Path, motion_time: float) -> None:
        self.path, self.motion_time = path, motion_time

    def position(self, t: float) -> Array:
        return self.path.position(t)

    def velocity(self, t: float) -> Array:
        return self.path.velocity(t)

    def acceleration(self, t: float) -> Array:
        return self.path.acceleration(t)


def joint_indices(nominal: FlexibleRobot, cfg: ControllerConfig) -> tuple[list[int], list[int]]:
    """(macro, micro) joint indices among the rigid joints, as the controller takes them."""
    rigid = nominal.rigid_joints
    macro = partition_macro_joints(nominal, cfg.constraint_joints)
    return [rigid.index(j) for j in macro], [rigid.index(j) for j in cfg.constraint_joints]


def solve_rigid(
    sc: Scenario, nominal: FlexibleRobot, cfg: ControllerConfig, path: Path, q0: Array, grid: int, micro_angles: Array
) -> RigidReference:
    """The rigid reference on ``grid`` intervals, as :meth:`Scenario.controller` builds the run's
    (its first solve from the start pose when the file gives ``initial_deg``), without the sag."""
    macro, micro = joint_indices(nominal, cfg)
    guess = None
    if "initial_deg" in sc.section("controller"):
        guess = np.array([a for j, a in zip(nominal.rigid_joints, q0, strict=True) if j not in cfg.constraint_joints])
    axes = tuple(cfg.axes)
    if nominal.base.floating:
        from ..control.floating import solve_floating_reference

        return solve_floating_reference(
            nominal, path, macro, micro, micro_angles, axes=axes, grid=grid, initial_guess=guess
        )
    return solve_reference(
        nominal.rigid(), path, macro, micro, micro_angles, sag_correction=False, axes=axes, grid=grid,
        initial_guess=guess,
    )  # fmt: skip


def nearest_reach(
    rigid: FlexibleRobot, q: Array, free: list[int], target: Array, ax: list[int], starts: Array
) -> tuple[float, Array]:
    """The smallest distance [m] from ``target`` (on ``ax``) to the end-effector moving the joints
    ``free`` (the others at ``q``), and the joint angles there: Levenberg-Marquardt from each of
    ``starts`` (rows: values of ``free``) on the rigid kinematics, the best kept."""
    best, best_q = math.inf, q.copy()
    for s in starts:
        x = q.copy()
        x[free] = s
        r = rigid.end_effector_position(x)[ax] - target
        f, lam = float(r @ r), 1e-3
        for _ in range(LM_ITERATIONS):
            if f < REACHED**2:
                break
            jac = rigid.end_effector_jacobian(x)[np.ix_(ax, free)]
            h = jac.T @ jac
            step = np.linalg.solve(h + lam * (np.diag(np.diag(h)) + 1e-9 * np.eye(len(free))), -jac.T @ r)
            y = x.copy()
            y[free] += step
            ry = rigid.end_effector_position(y)[ax] - target
            fy = float(ry @ ry)
            if fy < f:
                done = f - fy <= 1e-12 * f  # stationary: the nearest point of this start's basin
                x, r, f, lam = y, ry, fy, lam / 3.0
                if done:
                    break
            else:
                lam *= 4.0
                if lam > 1e8:
                    break
        if f < best:
            best, best_q = f, x
            if f < REACHED**2:
                break
    return math.sqrt(best), best_q


def search_starts(nominal: FlexibleRobot, joints: list[int], first: Array, seed: int) -> Array:
    """Starts of a nearest-point search: ``first``, then STARTS random angles within the joints'
    limits ([-pi, pi] without), seeded."""
    limits = list(nominal.joint_limits().values())
    rng = np.random.default_rng(seed)
    bounds = [lim if (lim := limits[j]) is not None else (-math.pi, math.pi) for j in joints]  # [rad or m]
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    return np.vstack([first, rng.uniform(lo, hi, (STARTS, len(joints)))])


def unreachable(
    sc: Scenario, nominal: FlexibleRobot, cfg: ControllerConfig, path: Path, q0: Array, grid: int, t: float
) -> ScenarioError:
    """The error of a path that leaves the macro arm's reach at ``t`` [s] (the first point where
    the rigid reference has no solution): how far out it goes with the micro joints at their
    reference angles (the worst of up to SCAN points from there to the end), and what helps."""
    rigid = nominal.rigid()
    macro, micro = joint_indices(nominal, cfg)
    ax = list(cfg.axes)
    angles = np.asarray(cfg.micro_angles, dtype=float)
    times = np.linspace(0.0, path.motion_time, grid + 1)
    k = int(np.argmin(np.abs(times - t)))
    points = np.array([path.position(float(u)) for u in times])
    x = q0.copy()
    x[micro] = angles
    if k > 0:  # the reference up to the last point solved: the search starts from it
        try:
            last = solve_rigid(sc, nominal, cfg, PathPrefix(path, float(times[k - 1])), q0, k - 1, angles)
            x = last.joints[-1].copy()
        except MicromacroError:
            pass
    out, xn = nearest_reach(rigid, x, macro, points[k, ax], ax, search_starts(nominal, macro, x[macro], seed=k))
    mo = ", ".join(f"{math.degrees(a):.1f}" for a in angles)
    if out < REACHED:  # reachable at the reference posture, not along the solve's branch
        return scenario_error(
            sc,
            f"the rigid reference cannot follow the path from t = {times[max(k - 1, 0)]:.3f} s to {t:.3f} s: the "
            f"point {vector_text(points[k])} m is within reach with the micro joints at [{mo}] deg, "
            "but on another branch "
            "of the macro arm's inverse kinematics than the one the reference started on: set [controller] "
            "initial_deg (a start pose on that branch, e.g. the elbow bent the other way) or a larger [controller] "
            "reference_grid",
            "controller.initial_deg",
        )
    # the worst point from there on: each search starts from the previous point's nearest
    worst, j_worst, x_worst, xw = out, k, xn, xn
    for j in np.unique(np.linspace(k, len(times) - 1, min(SCAN, len(times) - k)).round().astype(int))[1:]:
        o, xw = nearest_reach(rigid, xw, macro, points[j, ax], ax, xw[macro][None, :])
        if o > worst * (1.0 + 1e-6) + REACHED:  # ties: the first of the worst points
            worst, j_worst, x_worst = o, int(j), xw
    if j_worst != k:  # confirmed from every start
        worst, x_worst = nearest_reach(
            rigid, x_worst, macro, points[j_worst, ax], ax, search_starts(nominal, macro, x_worst[macro], seed=j_worst)
        )
    toward = np.zeros(3)
    toward[ax] = rigid.end_effector_position(x_worst)[ax] - points[j_worst, ax]  # to the nearest point reached
    hints = path_hints(sc, path, times, k, j_worst, toward)
    both = macro + micro
    free, xf = nearest_reach(
        rigid, x_worst, both, points[j_worst, ax], ax, search_starts(nominal, both, x_worst[both], j_worst)
    )
    if free < REACHED:
        posture = xf[micro]
        limits = list(nominal.joint_limits().values())
        within = all(
            (limit := limits[j]) is None or limit[0] <= a <= limit[1] for j, a in zip(micro, posture, strict=True)
        )
        if within:
            note = f"reaches the point at t = {times[j_worst]:.3f} s"
            try:
                solve_rigid(sc, nominal, cfg, path, q0, grid, posture)
                note = "every path point is then within reach"
            except MicromacroError:
                pass
            hints.append(
                (
                    "controller.micro_angles_deg",
                    f"[controller] micro_angles_deg = {degrees_text(posture)} (the micro posture: {note})",
                )
            )
        else:
            hints.append(
                (
                    "controller.micro_angles_deg",
                    "[controller] micro_angles_deg (another micro posture: the arm reaches the point)",
                )
            )
    else:
        hints.append(
            (
                "nominal.end_effector",
                "[nominal] end_effector (a tool frame farther out: no posture of the arm reaches the point)",
            )
        )
    where = (
        f"the path point {vector_text(points[k])} m at t = {times[k]:.3f} s is {out:.3g} m out of the macro arm's reach"
    )
    if j_worst != k:
        where = (
            f"the path leaves the macro arm's reach at t = {times[k]:.3f} s "
            f"(point {vector_text(points[k])} m) and is up "
            f"to {worst:.3g} m out of it at t = {times[j_worst]:.3f} s (point {vector_text(points[j_worst])} m)"
        )
    return scenario_error(
        sc,
        f"{where}, with the micro joints at their reference angles [{mo}] deg: what helps: {join_hints(hints)}",
        hints[0][0],
    )


def path_hints(sc: Scenario, path: Path, times: Array, k: int, worst: int, toward: Array) -> list[tuple[str, str]]:
    """The ``[path]`` keys that bring the path within reach, with the direction, as (key, hint):
    it leaves the reach at sample ``k`` of ``times``, ``toward`` [m] (3,) moves its sample
    ``worst`` to the nearest point reached."""
    hints: list[tuple[str, str]] = []
    dist = float(np.linalg.norm(toward))
    s_ok = timing(path, float(times[k - 1])) if k > 0 else 0.0  # the share of the path within reach
    if isinstance(path, ArcPath):
        phi = path.phi0 + path.theta_f * timing(path, float(times[worst]))  # (20)
        along = float(toward[0] * math.cos(phi) + toward[1] * math.sin(phi))  # the radial part of the move
        if "radius" not in sc.section("path"):  # derived: about the world z axis through the start point
            hints.append(
                (
                    "path.radius",
                    "[path] radius and centre (the derived arc turns about the world z axis through the start "
                    'point, which this arm cannot follow), or type = "line" with relative = true',
                )
            )
        elif abs(along) >= 0.3 * dist:
            hints.append(
                ("path.radius", f"[path] radius {'smaller' if along < 0 else 'larger'} (by about {abs(along):.2g} m)")
            )
        if k > 0:
            hints.append(
                (
                    "path.theta_f_deg",
                    f"[path] theta_f_deg at most about {math.degrees(path.theta_f * s_ok):.3g} (the arc is within "
                    "reach until there)",
                )
            )
        hints.append(("path.centre", f"[path] centre moved by about {vector_text(toward)} m"))
    elif isinstance(path, LinePath):
        if k == 0:
            hints.append(("path.start", f"[path] start moved by about {vector_text(toward)} m"))
        else:
            hints.append(
                ("path.end", f"[path] end closer to the start (the line is within reach for {s_ok:.0%} of its length)")
            )
            hints.append(("path.start", f"[path] start and end moved by about {vector_text(toward)} m"))
    if k == 0 and isinstance(path, LinePath) and not bool(sc.value("path", "relative", False)):
        hints.append(
            (
                "path.relative",
                "[path] relative = true (start, end and centre as offsets from the end-effector at the start pose)",
            )
        )
    return hints


def timing(path: Path, t: float) -> float:
    """The rest-to-rest timing s(t) = (1 - cos w t) / 2 of (20) [-] (w = pi / motion_time): 0 at
    the start, 1 at the end of the motion (the arc's and the line's)."""
    return 0.5 * (1.0 - math.cos(math.pi * min(max(t, 0.0), path.motion_time) / path.motion_time))


def join_hints(hints: list[tuple[str, str]]) -> str:
    return "; or ".join(text for _, text in hints)
