"""A scenario's feasibility, checked before any run (issue 29): cheap, no kernel, no integration.

:func:`check_feasibility` builds what a scenario derives from its robot (the nominal model, the
controller's settings, the start pose, the path: :class:`~micromacro.studies.scenarios.Scenario`'s
public methods) and checks, in this order:

1. the start pose within the joint limits (every kind);
2. every path point within the arm's full reach (kind ``"constraint"``): the distance from the
   first arm joint (a point on its axis, fixed to the base) to the point, on the constrained
   axes, against the sum of the link lengths from that joint to the end-effector (the macro arm's
   plus the micro arm's, every link straight): a necessary condition, whatever the posture;
3. the rigid reference solvable at every path point with the micro joints at their reference
   angles (:func:`~micromacro.control.reference.solve_reference` on the rigid model, the same
   grid as the run's reference up to :data:`MAX_POINTS` points; the run's own reference adds the
   nominal static sag under gravity, a correction of the same solve);
4. the rigid reference within the joint limits (URDF positions and rates) when ``[limits]
   positions`` / ``velocities`` is not ``"none"``: refused for ``"stop"``, a warning for ``"warn"``.

A failed check raises :class:`~micromacro.exceptions.ScenarioError` (``key``: the first key to
change) whose one line names the scenario file, where the check failed (joint, time, point), by
how much, and the keys that help in which direction. A passed one is a :class:`Check` with its
margin in the returned :class:`Feasibility`. ``micromacro check FILE_OR_CASE`` prints it.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..control.config import ControllerConfig
from ..control.paths import Path
from ..control.reference import RigidReference, micro_reach
from ..exceptions import ParameterError, PathError, ScenarioError
from ..model.robot import FlexibleRobot
from ..model.urdf import parse_urdf
from .feasibility_hints import (
    degrees_text,
    join_hints,
    joint_indices,
    path_hints,
    scenario_error,
    solve_rigid,
    unreachable,
    vector_text,
)
from .scenarios import Scenario, urdf_joint_limits

__all__ = ["MAX_POINTS", "Check", "Feasibility", "check_feasibility"]

Array = NDArray[np.float64]

MAX_POINTS = 201  # [points] path samples checked at most: the default reference grid (200 intervals) exactly


@dataclass(frozen=True)
class Check:
    """One check passed.

    Attributes:
        name: what was checked (``"start pose"``, ``"reach"``, ``"rigid reference"``,
            ``"reference positions"``, ``"reference rates"``).
        margin: how far from failing [``unit``]: the smallest distance to a limit, the reach
            left, the smallest singular value of the macro arm's Jacobian (0 at the edge of its
            workspace), or a rate's limit minus the peak rate; negative only for a ``"warn"``
            check that failed.
        unit: the margin's unit (``"rad"``, ``"m"``, ``"m/rad"``, ``"rad/s"``).
        detail: where the margin is smallest (joint, time), in words.
    """

    name: str
    margin: float
    unit: str
    detail: str

    def __str__(self) -> str:
        return f"{self.name}: margin {self.margin:.3g} {self.unit} ({self.detail})"


@dataclass(frozen=True)
class Feasibility:
    """What :func:`check_feasibility` found on a feasible scenario.

    Attributes:
        scenario: the scenario's name.
        source: its file.
        kind: ``[controller] kind``.
        checks: the checks passed, in order.
        points: the path points checked (0 for kinds other than ``"constraint"``).
        warnings: what a ``"warn"`` limit would report (one line each).
        seconds: the check's wall time [s] (the scenario's robot loading included).
    """

    scenario: str
    source: str
    kind: str
    checks: tuple[Check, ...]
    points: int
    warnings: tuple[str, ...]
    seconds: float

    def margin(self, name: str) -> float:
        """The margin of the check ``name`` [its unit]; raises KeyError when it was not run."""
        for c in self.checks:
            if c.name == name:
                return c.margin
        raise KeyError(f"no check {name!r}; checked: {', '.join(c.name for c in self.checks)}")

    def __str__(self) -> str:
        where = f", {self.points} path points" if self.points else ""
        lines = [f"{self.scenario}: feasible ({len(self.checks)} checks{where}, {self.seconds:.2f} s)"]
        lines += [f"  {c}" for c in self.checks]
        lines += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def check_feasibility(scenario: Scenario | str, *, points: int | None = None) -> Feasibility:
    """Check a scenario before any run: the start pose, the reach and the rigid reference along
    the path, its joint limits (the module's docstring); no kernel is compiled, nothing is
    integrated (a fraction of a second on the shipped cases).

    Args:
        scenario: a :class:`Scenario`, a shipped case's name or a scenario file's path.
        points: path samples to check (default: the run's ``reference_grid`` + 1, at most
            :data:`MAX_POINTS`).

    Returns:
        the checks passed with their margins.

    Raises:
        ScenarioError: one line naming the file, what failed where and by how much, and the keys
            to change with the direction that helps (``key``: the first of them). The scenario's
            own errors (a key naming no joint, ...) come as :meth:`Scenario.preflight` gives them.
    """
    start = time.perf_counter()
    sc = Scenario.load(scenario) if isinstance(scenario, str) else scenario
    nominal = sc.nominal_robot()
    warnings: list[str] = []
    if sc.kind != "constraint":
        checks = [_open_start_pose(sc, nominal)]
        n = 0
    else:
        cfg = sc.controller_config(nominal)
        q0, pose = _start_pose(sc, nominal, cfg)
        path = _pinned(sc, cfg).path(nominal)  # the derived micro posture written in: one scan, not two
        times = _times(path, cfg, points)
        n = len(times)
        checks = [pose]
        reach = _reach(sc, nominal, cfg, path, times)
        if reach is not None:
            checks.append(reach)
        ref, solved = _reference(sc, nominal, cfg, path, q0, len(times) - 1)
        checks.append(solved)
        checks += _reference_limits(sc, nominal, ref, warnings)
    return Feasibility(sc.name, str(sc.source), sc.kind, tuple(checks), n, tuple(warnings), time.perf_counter() - start)


# ------------------------------------------------------------------------------ helpers
def _pinned(sc: Scenario, cfg: ControllerConfig) -> Scenario:
    """``sc`` with the micro posture ``cfg`` derived written in as ``[controller]
    micro_angles_deg``: its :meth:`Scenario.path` then does not repeat the reach-margin scan
    (0.8 s on panda-flex); the same path to within a rounding of the angles (1e-16 rad)."""
    if "micro_angles_deg" in sc.section("controller"):
        return sc
    data = dict(sc.data)
    data["controller"] = {**sc.section("controller"), "micro_angles_deg": [math.degrees(a) for a in cfg.micro_angles]}
    return Scenario(name=sc.name, data=data, source=sc.source)


def _times(path: Path, cfg: ControllerConfig, points: int | None) -> Array:
    """The path's sample times [s]: the run's reference grid when it has at most MAX_POINTS points."""
    n = points if points is not None else min(int(cfg.reference_grid) + 1, MAX_POINTS)
    if n < 2:
        raise ParameterError(f"points must be at least 2 (the path's start and end), got {n}", name="points", value=n)
    return np.linspace(0.0, path.motion_time, n)


def _limit_margin(
    q: Array, names: Sequence[str], limits: dict[str, tuple[float, float] | None]
) -> tuple[float, str, int, float, float] | None:
    """(smallest distance to a limit [rad or m], joint, its index, lower, upper) over the joints
    with limits (negative: outside), or None when none has limits."""
    best = None
    for i, name in enumerate(names):
        lim = limits.get(name)
        if lim is None or not all(math.isfinite(b) for b in lim):
            continue
        m = min(q[i] - lim[0], lim[1] - q[i])
        if best is None or m < best[0]:
            best = (float(m), name, i, float(lim[0]), float(lim[1]))
    return best


# ------------------------------------------------------------------------------ 1. start pose
def _start_pose(sc: Scenario, nominal: FlexibleRobot, cfg: ControllerConfig) -> tuple[Array, Check]:
    """The start pose (:meth:`Scenario.start_pose`) and its distance to the joint limits; outside
    them, the joint, its value and limits and the key that sets it."""
    joints = nominal.rigid_joints
    limits = nominal.joint_limits()
    try:
        q = sc.start_pose(nominal, cfg)
    except ScenarioError as e:
        if e.key != "controller.initial_deg" or "outside the joint limits" not in str(e):
            raise
        # the same pose as start_pose builds it, to name the joint, its limits and the key
        q = nominal.default_pose()[: nominal.n_rigid]
        given = sc.value("controller", "initial_deg", {})  # joint -> [deg], checked when read
        initial = dict(given) if isinstance(given, Mapping) else {}
        for name, deg in initial.items():
            q[joints.index(name)] = math.radians(deg)
        for name, angle in zip(cfg.constraint_joints, cfg.micro_angles, strict=True):
            q[joints.index(name)] = angle
        worst = _limit_margin(q, joints, limits)
        if worst is None or worst[0] >= -1e-9:
            raise
        _, name, i, lo, hi = worst
        micro = name in cfg.constraint_joints
        key = "micro_angles_deg" if micro and "micro_angles_deg" in sc.section("controller") else "initial_deg"
        side, bound, want = ("upper", hi, "at most") if q[i] > hi else ("lower", lo, "at least")
        inside = hi - 0.05 * (hi - lo) if q[i] > hi else lo + 0.05 * (hi - lo)
        what = "the micro posture" if micro else "the start pose"
        raise scenario_error(
            sc,
            f"the start pose puts joint {name!r} at {math.degrees(q[i]):.4g} deg, beyond its {side} limit "
            f"{math.degrees(bound):.4g} deg (limits [{math.degrees(lo):.4g}, {math.degrees(hi):.4g}] deg): set "
            f"[controller] {key} for {name} to {want} {math.degrees(bound):.4g} deg ({what}; e.g. "
            f"{math.degrees(inside):.4g})",
            f"controller.{key}",
        ) from None
    worst = _limit_margin(q, joints, limits)
    if worst is None:
        return q, Check("start pose", math.inf, "rad", "no joint has position limits")
    return q, Check("start pose", worst[0], "rad", f"{worst[1]} at {math.degrees(q[worst[2]]):.4g} deg")


def _open_start_pose(sc: Scenario, nominal: FlexibleRobot) -> Check:
    """``[start] initial_deg`` of the other kinds against the joint limits (the other joints at 0)."""
    joints = nominal.rigid_joints
    limits = nominal.joint_limits()
    given = sc.value("start", "initial_deg", {})  # joint -> [deg], checked when read
    initial = dict(given) if isinstance(given, Mapping) else {}
    q = np.zeros(len(joints))
    for name, deg in initial.items():
        if name in joints:  # an unknown joint is the run's own error ([start] initial_deg)
            q[joints.index(name)] = math.radians(float(deg))
    worst = _limit_margin(q, joints, limits)
    if worst is None:
        return Check("start pose", math.inf, "rad", "no joint has position limits")
    margin, name, i, lo, hi = worst
    if margin < -1e-9:
        named = name in initial
        raise scenario_error(
            sc,
            f"the start pose puts joint {name!r} at {math.degrees(q[i]):.4g} deg, outside its limits "
            f"[{math.degrees(lo):.4g}, {math.degrees(hi):.4g}] deg: "
            + (
                f"set [start] initial_deg {name} within them"
                if named
                else f"name {name} in [start] initial_deg (within them; it starts at 0)"
            ),
            "start.initial_deg",
        )
    return Check("start pose", margin, "rad", f"{name} at {math.degrees(q[i]):.4g} deg")


# ------------------------------------------------------------------------------ 2. reach
def _chain(nominal: FlexibleRobot) -> tuple[str, Array, list[float]] | None:
    """(first arm joint, its origin [m] (3,), the lengths [m] from each arm joint to the next and
    from the last to the end-effector) on the rigid model at zero angles; None on a floating base
    or with a prismatic arm joint (no fixed origin, no fixed lengths)."""
    if nominal.base.floating:
        return None
    arm = nominal.arm_joints
    types = {j.get("name"): j.get("type") for j in parse_urdf(nominal.source_xml).getroot().findall("joint")}
    if not arm or any(types.get(j) == "prismatic" for j in arm):
        return None
    rigid = nominal.rigid()
    q0 = rigid.neutral()
    points = [rigid.end_effector_position(q0, frame=j) for j in arm] + [rigid.end_effector_position(q0)]
    return arm[0], points[0], [float(np.linalg.norm(b - a)) for a, b in itertools.pairwise(points)]


def _reach(sc: Scenario, nominal: FlexibleRobot, cfg: ControllerConfig, path: Path, times: Array) -> Check | None:
    """Every path point within the arm's full reach: ||(p - o)[axes]|| <= the chain's length (o
    the first arm joint's origin, on its axis and fixed to the base); None when not applicable."""
    chain = _chain(nominal)
    if chain is None:
        return None
    first, origin, lengths = chain
    arm = nominal.arm_joints
    k = min(arm.index(j) for j in cfg.constraint_joints)  # the micro arm starts at its first joint
    macro_len = sum(lengths[:k])
    micro_len = micro_reach(
        nominal, [nominal.rigid_joints.index(j) for j in cfg.constraint_joints]
    )  # = sum(lengths[k:])
    total = macro_len + micro_len
    ax = list(cfg.axes)
    p = np.array([path.position(float(t)) for t in times])
    d = np.linalg.norm((p - origin)[:, ax], axis=1)
    i = int(np.argmax(d))
    if d[i] > total:
        bad = int(np.flatnonzero(d > total)[0])
        excess = float(d[bad] - total)
        toward = np.zeros(3)
        toward[ax] = (origin - p[bad])[ax] / d[bad] * excess  # the shortest move into reach
        hints = path_hints(sc, path, times, bad, bad, toward)
        hints.append(("nominal.end_effector", "[nominal] end_effector (a tool frame farther out)"))
        raise scenario_error(
            sc,
            f"the path point {vector_text(p[bad])} m at t = {times[bad]:.3f} s is {d[bad]:.3g} m from joint {first!r}, "
            f"{excess:.3g} m beyond the arm's full reach {total:.3g} m (macro arm {macro_len:.3g} m + micro arm "
            f"{micro_len:.3g} m, every link straight): what helps: {join_hints(hints)}",
            hints[0][0],
        )
    return Check(
        "reach",
        float(total - d[i]),
        "m",
        f"full reach {total:.3g} m from {first}, nearest the edge at t = {times[i]:.3f} s",
    )


# ------------------------------------------------------------------------------ 3. rigid reference
def _reference(
    sc: Scenario, nominal: FlexibleRobot, cfg: ControllerConfig, path: Path, q0: Array, grid: int
) -> tuple[RigidReference, Check]:
    """The rigid reference solved at every sample, and its smallest macro singular value [m/rad]
    (0 at the edge of the macro arm's workspace); when a point has no solution: where, how far
    out, and which keys help."""
    angles = np.asarray(cfg.micro_angles, dtype=float)
    try:
        ref = solve_rigid(sc, nominal, cfg, path, q0, grid, angles)
    except PathError as e:
        if e.time is None:  # not a point out of reach (a malformed path, J* singular, ...)
            raise scenario_error(sc, f"[path]: {e}", "path") from None
        raise unreachable(sc, nominal, cfg, path, q0, grid, float(e.time)) from None
    rigid = nominal.rigid()
    macro, _ = joint_indices(nominal, cfg)
    ax = list(cfg.axes)
    sigma = np.array(
        [np.linalg.svd(rigid.end_effector_jacobian(q)[np.ix_(ax, macro)], compute_uv=False)[-1] for q in ref.joints]
    )
    i = int(np.argmin(sigma))
    return ref, Check(
        "rigid reference",
        float(sigma[i]),
        "m/rad",
        f"solved at {len(ref.times)} points with the micro joints at {degrees_text(angles)} deg; "
        "the macro arm's smallest "
        f"singular value at t = {ref.times[i]:.3f} s",
    )


# ------------------------------------------------------------------------------ 4. limits along it
def _reference_limits(sc: Scenario, nominal: FlexibleRobot, ref: RigidReference, warnings: list[str]) -> list[Check]:
    """The reference's joint angles and rates against the URDF limits when ``[limits] positions``
    / ``velocities`` is on (:func:`~micromacro.studies.scenarios.urdf_joint_limits`, as the run
    checks its output): ``"stop"`` refuses, ``"warn"`` adds a warning."""
    checks: list[Check] = []
    table = urdf_joint_limits(nominal)
    names = list(table)
    rates = ref.spline.derivative(1)(ref.times)  # q_r' on the grid [rad/s]
    for kind, key, unit in (("positions", "positions", "rad"), ("velocities", "velocities", "rad/s")):
        action = sc.value("limits", key, "none")
        if action == "none":
            continue
        best: tuple[float, str, float, float, float] | None = None  # margin, joint, time, value, limit
        for i, name in enumerate(names):
            lo, hi, vmax = table[name]
            if kind == "positions":
                m_lo, m_hi = ref.joints[:, i] - lo, hi - ref.joints[:, i]
                margins = np.minimum(m_lo, m_hi)
            else:
                margins = vmax - np.abs(rates[:, i])
            if not np.all(np.isfinite(margins)):
                continue
            j = int(np.argmin(margins))
            if best is None or margins[j] < best[0]:
                value = ref.joints[j, i] if kind == "positions" else rates[j, i]
                limit = (lo if m_lo[j] < m_hi[j] else hi) if kind == "positions" else math.copysign(vmax, value)
                best = (float(margins[j]), name, float(ref.times[j]), float(value), float(limit))
        name = "reference " + kind.replace("velocities", "rates")
        if best is None:
            checks.append(Check(name, math.inf, unit, "no joint has limits"))
            continue
        margin, joint, t, value, limit = best
        if margin < 0.0:
            if kind == "positions":
                hints = [
                    ("path", "[path] within the joint's range (radius, centre, theta_f_deg, start or end)"),
                    (
                        "controller.initial_deg",
                        "[controller] initial_deg (a start pose on another branch of the inverse kinematics)",
                    ),
                ]
            else:
                factor = abs(limit / value)
                hints = [
                    (
                        "path.w_over_pi",
                        f"[path] w_over_pi smaller (at most {factor:.2g} times its value: the rates scale with w)",
                    )
                ]
            message = (
                f"the rigid reference takes joint {joint!r} to {value:.4g} {unit} at t = {t:.3f} s, beyond its URDF "
                f"limit {limit:.4g} {unit}"
            )
            if action == "stop":
                hints.append((f"limits.{key}", f'[limits] {key} = "warn"'))
                raise scenario_error(
                    sc, f'{message} ([limits] {key} = "stop"): what helps: {join_hints(hints)}', hints[0][0]
                )
            warnings.append(message)
        checks.append(Check(name, margin, unit, f"{joint} at t = {t:.3f} s"))
    return checks
