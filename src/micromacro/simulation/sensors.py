"""The measurement model of a sampled-data controller: what the law reads at each sample instant.

At the control sample t_k [s] the controller reads (:class:`Sensors`, settings
:class:`~micromacro.control.config.SensorConfig`):

    theta_m = quantise(theta + n_theta),  theta_m' = theta' + n_rate         (joint encoders, rates)
    e_m     = e + n_e,                    e_m'     = e' + n_e'               (elastic measurement)
    p_m, p_m' = p(x(t_j)) + n_p, J(q(t_j)) q'(t_j) + n_p'                    (endpoint sensor)
    delta_m, delta_m' = p_m - p_d(t_k), p_m' - p_d'(t_k) on the constrained axes   (2)

with every n a zero-mean Gaussian of the configured standard deviation drawn from one seeded
generator in a fixed order (per control sample: the 2 n joint-space values; per endpoint sample:
the 6 endpoint values), so the same seed gives the same run bit for bit. quantise rounds to the
encoder's count 2 pi / counts [rad]. t_j is the newest endpoint sample (taken every
``control rate / endpoint rate`` control samples) at least ``endpoint_latency_s`` old; before
the first one is due, the sample at the run's start (the arm rests there before t0). The law
does not know the latency: it compares the stale position with the path at t_k. With
``measurement = "nominal-kinematics"`` the endpoint sensor is not used: delta_m comes from the
measured coordinates through the nominal kinematics.

The torques are then the controller's law (:meth:`ConstraintController.torques`, the same
:func:`micromacro.control.law.constraint_law` as the closed loop's kernel) at the measured values.
Ideal sensors (:attr:`SensorConfig.ideal`) are not modelled at all: the sampled loop evaluates its
kernel on the true state, so a zero-noise configuration gives the noiseless run exactly.

"At rest" with noise (:func:`rest_speed`): the noisy torques keep the true plant moving at a
level set by the noise (measured on fig3a with 5 kg m^2 rotor inertia at 1 kHz and the noise of
tests/test_sensors.py: joint rates of 4.6e-4 rad/s after 15 s of settling, in the loop's lightly
damped 0.9 Hz mode), so no joint-rate tolerance of encoder class is ever met. What the
compensation procedure reads is the path error delta at rest (eqs. 18-19), and that settles: the
rest test then uses the rate of change of the true path error's mean over consecutive windows,
|mean delta over the last :data:`REST_WINDOW` s - mean over the window before| / REST_WINDOW
[m/s], against the same tolerance ([rest] velocity).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..control import law
from ..control.config import SENSOR_NOISE, SensorConfig
from ..control.controller import ConstraintController
from ..control.paths import kinematics
from ..model.measurement import coordinate_map
from ..model.robot import FlexibleRobot
from ..results.result import SimulationResult

Array = NDArray[np.float64]
REST_WINDOW = 1.0  # [s] the window of the mean rate that decides "at rest" with sensor noise


class Sensors:
    """The measurements of one run (one generator: build a new one per run).

    Args:
        config: the sensor settings.
        plant: the actual robot (the endpoint sensor measures its end-effector).
        controller: the controller (its nominal model, path, axes and measurement setting).
        rate_hz: the control rate [Hz] (the endpoint rate divides it: checked by the config).
    """

    def __init__(
        self, config: SensorConfig, plant: FlexibleRobot, controller: ConstraintController, rate_hz: float
    ) -> None:
        self.config, self.plant, self.controller = config, plant, controller
        self.rng = np.random.default_rng(config.seed)
        n, nr = plant.nq, plant.n_rigid
        self.n, self.nr = n, nr
        c = config
        self.sigma_x = np.concatenate(
            [
                np.full(nr, c.encoder_noise),
                np.full(n - nr, c.elastic_noise),
                np.full(nr, c.rate_noise),
                np.full(n - nr, c.elastic_rate_noise),
            ]
        )
        self.sigma_p = np.concatenate([np.full(3, c.endpoint_noise), np.full(3, c.endpoint_rate_noise)])
        self.count = None if c.encoder_counts is None else 2.0 * math.pi / c.encoder_counts  # [rad]
        self.every, self.latency = c.endpoint_steps(rate_hz)
        self.endpoint = controller.config.measurement == "endpoint"
        self.ax = np.asarray(controller.ax, dtype=np.int64)
        self._history: list[tuple[int, Array, Array]] = []  # (k, p_m, p_m') of the endpoint samples
        self.T = coordinate_map(plant, controller.nominal)  # the controller's coordinates per plant one (M1)

    def joints(self, x: Array) -> Array:
        """[q_m; q_m'] (2 n,): the state with the joint-space noise of one sample, the encoders quantised."""
        xm = x + self.sigma_x * self.rng.standard_normal(x.size)
        if self.count is not None:
            xm[: self.nr] = self.count * np.round(xm[: self.nr] / self.count)
        return xm

    def _endpoint(self, k: int, x: Array) -> tuple[Array, Array]:
        """(p_m, p_m') [m, m/s] the controller reads at control sample k (true state x there)."""
        if k % self.every == 0:
            q, v = x[: self.n], x[self.n :]
            p = np.asarray(self.plant.end_effector_position(q), dtype=np.float64)
            dp = np.asarray(self.plant.end_effector_jacobian(q), dtype=np.float64) @ v
            noise = self.sigma_p * self.rng.standard_normal(6)
            self._history.append((k, p + noise[:3], dp + noise[3:]))
        due = k - self.latency
        fresh = [h for h in self._history if h[0] <= due]
        k_j, p_m, dp_m = fresh[-1] if fresh else self._history[0]
        self._history = [h for h in self._history if h[0] >= k_j]  # older ones are never read again
        return p_m, dp_m

    def measure(self, k: int, t: float, x: Array) -> tuple[Array, Array, Array, Array]:
        """(q_m, q_m', delta_m, delta_m') [rad, m; rad/s, m/s; m; m/s] at control sample k, time t [s],
        from the true state x = [q; q'] (2 n,)."""
        xm = self.joints(x)
        q_m, v_m = xm[: self.n], xm[self.n :]
        if self.endpoint:
            p_m, dp_m = self._endpoint(k, x)
        else:
            nom, qn, vn = self.controller.nominal, self.T @ q_m, self.T @ v_m
            p_m = np.asarray(nom.end_effector_position(qn), dtype=np.float64)
            dp_m = np.asarray(nom.end_effector_jacobian(qn), dtype=np.float64) @ vn
        rows = np.ascontiguousarray(kinematics(self.controller.path, t), dtype=np.float64)
        delta, ddelta = np.empty(len(self.ax)), np.empty(len(self.ax))
        law.path_error(np.ascontiguousarray(p_m), np.ascontiguousarray(dp_m), rows, self.ax, delta, ddelta)  # (2)
        return q_m, v_m, delta, ddelta

    def torques(self, k: int, t: float, x: Array) -> Array:
        """tau = [U; C] [N m] (m,) the law computes at control sample k from the measurements."""
        q_m, v_m, delta, ddelta = self.measure(k, t, x)
        tau, *_ = self.controller.torques(t, self.T @ q_m, self.T @ v_m, delta, ddelta)  # (M1)
        return np.asarray(tau, dtype=np.float64)


def describe(config: SensorConfig | None) -> dict[str, object] | None:
    """The sensor settings for a result's metadata (``None``: ideal sensors, none configured)."""
    return None if config is None else config.to_dict()


def rest_speed(result: SimulationResult, config: SensorConfig | None, window: float = REST_WINDOW) -> float:
    """The speed the rest test compares with its tolerance: the largest coordinate rate at the last
    output sample [rad/s, m/s]; with sensor noise (:attr:`SensorConfig.noisy`), the rate of change
    of the true path error's mean over the last two ``window`` [s] windows [m/s] (module
    docstring); ``inf`` when the run is shorter than two windows."""
    if config is None or not config.noisy:
        return float(np.abs(result.v[-1]).max())
    t_end = float(result.t[-1])
    last = result.t > t_end - window
    before = (result.t > t_end - 2 * window) & ~last
    if not last.any() or not before.any() or float(result.t[0]) > t_end - 2 * window:
        return math.inf
    change = result.delta[last].mean(axis=0) - result.delta[before].mean(axis=0)
    return float(np.abs(change).max() / window)


__all__ = ["REST_WINDOW", "SENSOR_NOISE", "Sensors", "describe", "rest_speed"]
