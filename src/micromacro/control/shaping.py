"""Input shaping of the macro joints' reference: ZV and ZVD shapers from the locked modes.

An input shaper is a sequence of impulses (A_i, t_i), sum A_i = 1; the shaped reference is the
reference convolved with it, q_s(t) = sum_i A_i q_r(t - t_i). A linear mode of natural frequency
w [rad/s] and damping ratio zeta driven by q_s is left, after the move, with the residual
vibration of the unshaped move (each measured the same time after its move ends) times

    V(w, zeta) = exp(-zeta w t_k) abs(sum_i A_i exp(zeta w t_i) exp(j w_d t_i)),   w_d = w sqrt(1 - zeta^2)

(Singer and Seering, "Preshaping command inputs to reduce system vibration", ASME J. Dynamic
Systems, Measurement, and Control 112(1), 1990, eq. 4 and 5; :func:`residual_vibration`). With
K = exp(-zeta pi / sqrt(1 - zeta^2)) and the damped half period T = pi / w_d [s]:

- ZV (zero vibration): A = [1, K] / (1 + K), t = [0, T]; V = 0 at (w, zeta);
- ZVD (zero vibration and derivative): A = [1, 2 K, K^2] / (1 + K)^2, t = [0, T, 2 T]; V and
  dV/dw = 0 at (w, zeta): robust to an error in w, at twice the delay.

Several modes: the shapers of each convolved (Singer and Seering, sec. 4), :func:`convolve`.

:class:`ShapedComputedTorque` is the rigid computed torque
(:mod:`micromacro.control.computed_torque`) tracking the task's reference with its macro joints'
part shaped (the micro joints' reference is constant, unchanged by a shaper); the shaper is
designed for the nominal model's locked (clamped-joint) modes at the start of the task
(:func:`locked_modes`): the frequencies at which the macro arm vibrates when its joints follow
their reference closely. The shaped move ends later than the path's by the shaper's length.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from ..exceptions import ControlError
from ..model.robot import FlexibleRobot
from .computed_torque import ComputedTorqueModel, RigidComputedTorque, computed_torque_model
from .task import JointGains, JointTask

Array = NDArray[np.float64]


class Shaper(NamedTuple):
    """An input shaper's impulses: ``amplitudes`` A_i (k,) [-], summing to 1, at ``times`` t_i
    (k,) [s], ascending from 0."""

    amplitudes: Array
    times: Array

    @property
    def duration(self) -> float:
        """The last impulse's time [s]: how much later the shaped move ends."""
        return float(self.times[-1])


def _damped(frequency_hz: float, damping: float) -> tuple[float, float]:
    """(K, T): K = exp(-zeta pi / sqrt(1 - zeta^2)), T = pi / w_d [s]; :class:`ControlError`
    unless frequency_hz > 0 [Hz] and 0 <= damping < 1."""
    if not (math.isfinite(frequency_hz) and frequency_hz > 0):
        raise ControlError(f"a shaper's frequency must be finite and > 0 [Hz], got {frequency_hz!r}", setting="shaper")
    if not (math.isfinite(damping) and 0.0 <= damping < 1.0):
        raise ControlError(f"a shaper's damping ratio must lie in [0, 1), got {damping!r}", setting="shaper")
    root = math.sqrt(1.0 - damping * damping)
    return math.exp(-damping * math.pi / root), math.pi / (2.0 * math.pi * frequency_hz * root)


def zv_shaper(frequency_hz: float, damping: float) -> Shaper:
    """The ZV shaper of a mode of ``frequency_hz`` [Hz] and damping ratio ``damping`` [-]
    (Singer and Seering 1990): A = [1, K] / (1 + K), t = [0, T]."""
    k, half = _damped(frequency_hz, damping)
    return _shaper([1.0 / (1.0 + k), k / (1.0 + k)], [0.0, half])


def zvd_shaper(frequency_hz: float, damping: float) -> Shaper:
    """The ZVD shaper (Singer and Seering 1990): A = [1, 2 K, K^2] / (1 + K)^2, t = [0, T, 2 T]."""
    k, half = _damped(frequency_hz, damping)
    s = (1.0 + k) ** 2
    return _shaper([1.0 / s, 2.0 * k / s, k * k / s], [0.0, half, 2.0 * half])


SHAPERS = {"zv": zv_shaper, "zvd": zvd_shaper}


def _shaper(amplitudes: object, times: object) -> Shaper:
    a, t = np.array(amplitudes, dtype=np.float64), np.array(times, dtype=np.float64)
    a.setflags(write=False)
    t.setflags(write=False)
    return Shaper(a, t)


def convolve(a: Shaper, b: Shaper) -> Shaper:
    """The shaper of ``a`` followed by ``b``: the impulses A_i B_j at t_i + t_j, coincident
    times (within 1e-12 s) merged."""
    amp = np.outer(a.amplitudes, b.amplitudes).ravel()
    times = np.add.outer(a.times, b.times).ravel()
    order = np.argsort(times, kind="stable")
    amp, times = amp[order], times[order]
    keep_a, keep_t = [float(amp[0])], [float(times[0])]
    for ai, ti in zip(amp[1:], times[1:], strict=True):
        if ti - keep_t[-1] <= 1e-12:
            keep_a[-1] += float(ai)
        else:
            keep_a.append(float(ai))
            keep_t.append(float(ti))
    return _shaper(keep_a, keep_t)


def residual_vibration(shaper: Shaper, frequency_hz: float, damping: float) -> float:
    """V(w, zeta) [-] (Singer and Seering 1990, eq. 4-5): the residual vibration of a mode of
    ``frequency_hz`` [Hz] and damping ratio ``damping`` after the shaped move, relative to the
    unshaped move's."""
    w = 2.0 * math.pi * frequency_hz
    wd = w * math.sqrt(1.0 - damping * damping)
    a, t = shaper.amplitudes, shaper.times
    z = np.sum(a * np.exp(damping * w * t) * np.exp(1j * wd * t))
    return float(math.exp(-damping * w * t[-1]) * abs(z))


def locked_modes(nominal: FlexibleRobot, q: Array) -> tuple[Array, Array]:
    """The locked (clamped-joint) modes of ``nominal`` at the configuration ``q`` (nq,): their
    natural frequencies [Hz], ascending, and damping ratios [-]: K_ee phi = w^2 M_ee phi with the
    elastic blocks of K and M(q) (:meth:`FlexibleRobot.natural_frequencies` with ``locked``), and
    zeta_i = phi_i^T D_ee phi_i / (2 w_i) for M_ee-normalised phi_i (the modal damping's diagonal;
    its small off-diagonal terms are dropped)."""
    s = nominal.elastic_index
    if nominal.n_elastic == 0:
        return np.zeros(0), np.zeros(0)
    m = nominal.mass_matrix(q)[s, s]
    w2, phi = scipy.linalg.eigh(nominal.stiffness_matrix[s, s], m)
    w = np.sqrt(np.maximum(w2, 0.0))
    d = np.einsum("ki,kl,li->i", phi, nominal.damping_matrix[s, s], phi)
    zeta = np.where(w > 0, d / (2.0 * np.where(w > 0, w, 1.0)), 0.0)
    return w / (2.0 * math.pi), zeta


def design_shaper(nominal: FlexibleRobot, q: Array, kind: str = "zvd", modes: int | None = None) -> Shaper:
    """The ``kind`` ("zv" or "zvd") shapers of the lowest ``modes`` (default: all) locked modes of
    ``nominal`` at ``q`` (:func:`locked_modes`), convolved."""
    if kind not in SHAPERS:
        raise ControlError(f"unknown shaper {kind!r}; valid: {', '.join(SHAPERS)}", setting="shaper")
    freq, zeta = locked_modes(nominal, q)
    if freq.size == 0:
        raise ControlError(
            f"the controller's model {nominal.name!r} has no elastic modes to shape for", setting="shaper"
        )
    count = freq.size if modes is None else int(modes)
    if not 1 <= count <= freq.size:
        raise ControlError(f"modes must lie in [1, {freq.size}] (the locked modes), got {modes!r}", setting="modes")
    out = SHAPERS[kind](float(freq[0]), float(zeta[0]))
    for f, z in zip(freq[1:count], zeta[1:count], strict=True):
        out = convolve(out, SHAPERS[kind](float(f), float(z)))
    return out


class ShapedComputedTorque(RigidComputedTorque):
    """Rigid computed torque along the task's reference, its macro joints' part input-shaped.

    Args:
        nominal: the controller's model (its locked modes design the shaper, its rigid version
            is the computed torque's).
        task: the joint task.
        gains: Kp [1/s^2], Kd [1/s] per rigid joint (default ``task.gains``).
        shaper: "zvd" (default) or "zv", designed by :func:`design_shaper` at the task's start,
            or a :class:`Shaper` of your own.
        modes: the lowest locked modes to shape for (default: all).
        plant: the robot whose state is read (default ``nominal``).

    Attributes:
        shaper: the impulses (:class:`Shaper`); frequencies_hz, damping_ratios: the locked modes
            designed for (empty for a given shaper).
    """

    kind = "shaped"

    def __init__(
        self,
        nominal: FlexibleRobot,
        task: JointTask,
        gains: JointGains | None = None,
        *,
        shaper: str | Shaper = "zvd",
        modes: int | None = None,
        plant: FlexibleRobot | None = None,
    ) -> None:
        q0 = task.state(float(task.joints.knots[0]))[0]
        if isinstance(shaper, Shaper):
            self.shaper_kind = "given"
            self.shaper = shaper
            self.frequencies_hz, self.damping_ratios = np.zeros(0), np.zeros(0)
        else:
            self.shaper_kind = str(shaper)
            self.shaper = design_shaper(nominal, q0, self.shaper_kind, modes)
            freq, zeta = locked_modes(nominal, q0)
            count = freq.size if modes is None else int(modes)
            self.frequencies_hz, self.damping_ratios = freq[:count], zeta[:count]
        a, t = self.shaper
        if a.ndim != 1 or a.shape != t.shape or a.size == 0 or abs(float(np.sum(a)) - 1.0) > 1e-9 or t[0] != 0.0:
            raise ControlError(
                "a shaper needs k amplitudes summing to 1 at k ascending times from 0 [s], got "
                f"{np.asarray(a).tolist()} at {np.asarray(t).tolist()}",
                setting="shaper",
            )
        if np.any(np.diff(t) < 0):
            raise ControlError(f"the shaper's times [s] must ascend, got {t.tolist()}", setting="shaper")
        super().__init__(nominal, task, gains, plant=plant)

    def _model(self, gains: JointGains | None) -> ComputedTorqueModel:
        a, t = self.shaper
        return computed_torque_model(self.nominal, self.task, gains, self.task.macro, a, t)

    def describe(self) -> dict[str, object]:
        out = super().describe()
        out.update(
            shaper=self.shaper_kind,
            amplitudes=self.shaper.amplitudes.tolist(),
            times_s=self.shaper.times.tolist(),
            frequencies_hz=self.frequencies_hz.tolist(),
            damping_ratios=self.damping_ratios.tolist(),
        )
        return out
