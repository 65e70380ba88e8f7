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
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..control.config import ControllerConfig
from ..control.paths import ArcPath, LinePath, Path
from ..control.reference import RigidReference, micro_reach, solve_reference
from ..exceptions import MicromacroError, ParameterError, PathError, ScenarioError
from ..model.robot import FlexibleRobot
from ..model.urdf import parse_urdf
from .scenarios import Scenario, urdf_joint_limits

__all__ = ["MAX_POINTS", "Check", "Feasibility", "check_feasibility"]

Array = NDArray[np.float64]

MAX_POINTS = 201  # [points] path samples checked at most: the default reference grid (200 intervals) exactly
REACHED = 1e-9  # [m] a point whose nearest reachable point is closer than this counts as reached
STARTS = 8  # [-] random starts of the nearest-point search (besides the start pose), seeded
LM_ITERATIONS = 80  # [-] Levenberg-Marquardt steps of one nearest-point search
SCAN = 25  # [points] path points searched for the worst one once the path has left the reach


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
def _error(sc: Scenario, message: str, key: str) -> ScenarioError:
    return ScenarioError(f"{sc.source}: {message}", scenario=str(sc.source), key=key)


def _deg(values: Sequence[float] | Array) -> str:
    return "[" + ", ".join(f"{math.degrees(float(v)):.1f}" for v in values) + "]"


def _vector(v: Array) -> str:
    """A position or a move [m] in 3 significant digits, to 0.1 mm."""
    return "[" + ", ".join(f"{float(x):.3g}" for x in np.round(np.asarray(v, dtype=float), 4) + 0.0) + "]"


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
        initial = dict(sc.value("controller", "initial_deg", {}) or {})  # type: ignore[call-overload]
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
        raise _error(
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
    initial = dict(sc.value("start", "initial_deg", {}) or {})  # type: ignore[call-overload]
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
        raise _error(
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
        hints = _path_hints(sc, path, times, bad, bad, toward)
        hints.append(("nominal.end_effector", "[nominal] end_effector (a tool frame farther out)"))
        raise _error(
            sc,
            f"the path point {_vector(p[bad])} m at t = {times[bad]:.3f} s is {d[bad]:.3g} m from joint {first!r}, "
            f"{excess:.3g} m beyond the arm's full reach {total:.3g} m (macro arm {macro_len:.3g} m + micro arm "
            f"{micro_len:.3g} m, every link straight): what helps: {_join(hints)}",
            hints[0][0],
        )
    return Check(
        "reach",
        float(total - d[i]),
        "m",
        f"full reach {total:.3g} m from {first}, nearest the edge at t = {times[i]:.3f} s",
    )


# ------------------------------------------------------------------------------ 3. rigid reference
class _Prefix:
    """The first ``motion_time`` [s] of a path (a :class:`Path`): the reference up to a point."""

    def __init__(self, path: Path, motion_time: float) -> None:
        self.path, self.motion_time = path, motion_time

    def position(self, t: float) -> Array:
        return self.path.position(t)

    def velocity(self, t: float) -> Array:
        return self.path.velocity(t)

    def acceleration(self, t: float) -> Array:
        return self.path.acceleration(t)


def _indices(nominal: FlexibleRobot, cfg: ControllerConfig) -> tuple[list[int], list[int]]:
    """(macro, micro) joint indices among the rigid joints, as the controller takes them."""
    rigid = nominal.rigid_joints
    macro = [j for j in nominal.actuator_names if j not in cfg.constraint_joints and j not in nominal.base_joints]
    return [rigid.index(j) for j in macro], [rigid.index(j) for j in cfg.constraint_joints]


def _solve(
    sc: Scenario, nominal: FlexibleRobot, cfg: ControllerConfig, path: Path, q0: Array, grid: int, micro_angles: Array
) -> RigidReference:
    """The rigid reference on ``grid`` intervals, as :meth:`Scenario.controller` builds the run's
    (its first solve from the start pose when the file gives ``initial_deg``), without the sag."""
    macro, micro = _indices(nominal, cfg)
    guess = None
    if "initial_deg" in sc.section("controller"):
        guess = np.array([a for j, a in zip(nominal.rigid_joints, q0, strict=True) if j not in cfg.constraint_joints])
    common = {"axes": tuple(cfg.axes), "grid": grid, "initial_guess": guess}
    if nominal.base.floating:
        from ..control.floating import solve_floating_reference

        return solve_floating_reference(nominal, path, macro, micro, micro_angles, **common)  # type: ignore[arg-type]
    return solve_reference(nominal.rigid(), path, macro, micro, micro_angles, sag_correction=False, **common)  # type: ignore[arg-type]


def _reference(
    sc: Scenario, nominal: FlexibleRobot, cfg: ControllerConfig, path: Path, q0: Array, grid: int
) -> tuple[RigidReference, Check]:
    """The rigid reference solved at every sample, and its smallest macro singular value [m/rad]
    (0 at the edge of the macro arm's workspace); when a point has no solution: where, how far
    out, and which keys help."""
    angles = np.asarray(cfg.micro_angles, dtype=float)
    try:
        ref = _solve(sc, nominal, cfg, path, q0, grid, angles)
    except PathError as e:
        if e.time is None:  # not a point out of reach (a malformed path, J* singular, ...)
            raise _error(sc, f"[path]: {e}", "path") from None
        raise _unreachable(sc, nominal, cfg, path, q0, grid, float(e.time)) from None
    rigid = nominal.rigid()
    macro, _ = _indices(nominal, cfg)
    ax = list(cfg.axes)
    sigma = np.array(
        [np.linalg.svd(rigid.end_effector_jacobian(q)[np.ix_(ax, macro)], compute_uv=False)[-1] for q in ref.joints]
    )
    i = int(np.argmin(sigma))
    return ref, Check(
        "rigid reference",
        float(sigma[i]),
        "m/rad",
        f"solved at {len(ref.times)} points with the micro joints at {_deg(angles)} deg; the macro arm's smallest "
        f"singular value at t = {ref.times[i]:.3f} s",
    )


def _nearest(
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


def _starts(nominal: FlexibleRobot, joints: list[int], first: Array, seed: int) -> Array:
    """Starts of a nearest-point search: ``first``, then STARTS random angles within the joints'
    limits ([-pi, pi] without), seeded."""
    limits = list(nominal.joint_limits().values())
    rng = np.random.default_rng(seed)
    lo = np.array([limits[j][0] if limits[j] is not None else -math.pi for j in joints])  # type: ignore[index]
    hi = np.array([limits[j][1] if limits[j] is not None else math.pi for j in joints])  # type: ignore[index]
    return np.vstack([first, rng.uniform(lo, hi, (STARTS, len(joints)))])


def _unreachable(
    sc: Scenario, nominal: FlexibleRobot, cfg: ControllerConfig, path: Path, q0: Array, grid: int, t: float
) -> ScenarioError:
    """The error of a path that leaves the macro arm's reach at ``t`` [s] (the first point where
    the rigid reference has no solution): how far out it goes with the micro joints at their
    reference angles (the worst of up to SCAN points from there to the end), and what helps."""
    rigid = nominal.rigid()
    macro, micro = _indices(nominal, cfg)
    ax = list(cfg.axes)
    angles = np.asarray(cfg.micro_angles, dtype=float)
    times = np.linspace(0.0, path.motion_time, grid + 1)
    k = int(np.argmin(np.abs(times - t)))
    points = np.array([path.position(float(u)) for u in times])
    x = q0.copy()
    x[micro] = angles
    if k > 0:  # the reference up to the last point solved: the search starts from it
        try:
            last = _solve(sc, nominal, cfg, _Prefix(path, float(times[k - 1])), q0, k - 1, angles)
            x = last.joints[-1].copy()
        except MicromacroError:
            pass
    out, xn = _nearest(rigid, x, macro, points[k, ax], ax, _starts(nominal, macro, x[macro], seed=k))
    mo = ", ".join(f"{math.degrees(a):.1f}" for a in angles)
    if out < REACHED:  # reachable at the reference posture, not along the solve's branch
        return _error(
            sc,
            f"the rigid reference cannot follow the path from t = {times[max(k - 1, 0)]:.3f} s to {t:.3f} s: the "
            f"point {_vector(points[k])} m is within reach with the micro joints at [{mo}] deg, but on another branch "
            "of the macro arm's inverse kinematics than the one the reference started on: set [controller] "
            "initial_deg (a start pose on that branch, e.g. the elbow bent the other way) or a larger [controller] "
            "reference_grid",
            "controller.initial_deg",
        )
    # the worst point from there on: each search starts from the previous point's nearest
    worst, j_worst, x_worst, xw = out, k, xn, xn
    for j in np.unique(np.linspace(k, len(times) - 1, min(SCAN, len(times) - k)).round().astype(int))[1:]:
        o, xw = _nearest(rigid, xw, macro, points[j, ax], ax, xw[macro][None, :])
        if o > worst * (1.0 + 1e-6) + REACHED:  # ties: the first of the worst points
            worst, j_worst, x_worst = o, int(j), xw
    if j_worst != k:  # confirmed from every start
        worst, x_worst = _nearest(
            rigid, x_worst, macro, points[j_worst, ax], ax, _starts(nominal, macro, x_worst[macro], seed=j_worst)
        )
    toward = np.zeros(3)
    toward[ax] = rigid.end_effector_position(x_worst)[ax] - points[j_worst, ax]  # to the nearest point reached
    hints = _path_hints(sc, path, times, k, j_worst, toward)
    both = macro + micro
    free, xf = _nearest(rigid, x_worst, both, points[j_worst, ax], ax, _starts(nominal, both, x_worst[both], j_worst))
    if free < REACHED:
        posture = xf[micro]
        limits = list(nominal.joint_limits().values())
        within = all(
            limits[j] is None or limits[j][0] <= a <= limits[j][1]  # type: ignore[index]
            for j, a in zip(micro, posture, strict=True)
        )
        if within:
            note = f"reaches the point at t = {times[j_worst]:.3f} s"
            try:
                _solve(sc, nominal, cfg, path, q0, grid, posture)
                note = "every path point is then within reach"
            except MicromacroError:
                pass
            hints.append(
                (
                    "controller.micro_angles_deg",
                    f"[controller] micro_angles_deg = {_deg(posture)} (the micro posture: {note})",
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
    where = f"the path point {_vector(points[k])} m at t = {times[k]:.3f} s is {out:.3g} m out of the macro arm's reach"
    if j_worst != k:
        where = (
            f"the path leaves the macro arm's reach at t = {times[k]:.3f} s (point {_vector(points[k])} m) and is up "
            f"to {worst:.3g} m out of it at t = {times[j_worst]:.3f} s (point {_vector(points[j_worst])} m)"
        )
    return _error(
        sc,
        f"{where}, with the micro joints at their reference angles [{mo}] deg: what helps: {_join(hints)}",
        hints[0][0],
    )


def _path_hints(sc: Scenario, path: Path, times: Array, k: int, worst: int, toward: Array) -> list[tuple[str, str]]:
    """The ``[path]`` keys that bring the path within reach, with the direction, as (key, hint):
    it leaves the reach at sample ``k`` of ``times``, ``toward`` [m] (3,) moves its sample
    ``worst`` to the nearest point reached."""
    hints: list[tuple[str, str]] = []
    dist = float(np.linalg.norm(toward))
    s_ok = _s(path, float(times[k - 1])) if k > 0 else 0.0  # the share of the path within reach
    if isinstance(path, ArcPath):
        phi = path.phi0 + path.theta_f * _s(path, float(times[worst]))  # (20)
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
        hints.append(("path.centre", f"[path] centre moved by about {_vector(toward)} m"))
    elif isinstance(path, LinePath):
        if k == 0:
            hints.append(("path.start", f"[path] start moved by about {_vector(toward)} m"))
        else:
            hints.append(
                ("path.end", f"[path] end closer to the start (the line is within reach for {s_ok:.0%} of its length)")
            )
            hints.append(("path.start", f"[path] start and end moved by about {_vector(toward)} m"))
    if k == 0 and isinstance(path, LinePath) and not bool(sc.value("path", "relative", False)):
        hints.append(
            (
                "path.relative",
                "[path] relative = true (start, end and centre as offsets from the end-effector at the start pose)",
            )
        )
    return hints


def _s(path: Path, t: float) -> float:
    """The rest-to-rest timing s(t) = (1 - cos w t) / 2 of (20) [-] (w = pi / motion_time): 0 at
    the start, 1 at the end of the motion (the arc's and the line's)."""
    return 0.5 * (1.0 - math.cos(math.pi * min(max(t, 0.0), path.motion_time) / path.motion_time))


def _join(hints: list[tuple[str, str]]) -> str:
    return "; or ".join(text for _, text in hints)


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
                raise _error(sc, f'{message} ([limits] {key} = "stop"): what helps: {_join(hints)}', hints[0][0])
            warnings.append(message)
        checks.append(Check(name, margin, unit, f"{joint} at t = {t:.3f} s"))
    return checks
