"""How a run ended: one status, written as the same string by scenarios, sweeps and the CLI."""

from __future__ import annotations

import enum


class Status(enum.StrEnum):
    """The outcome of a scenario's procedure (a row of a sweep, a case of ``reproduce``).

    The members are strings (``Status.OK == "ok"``, ``json.dumps`` and pandas write ``"ok"``),
    so files written before this enum read the same. :func:`micromacro.studies.scenarios.run`
    is the one place that maps what happened to a status; this is the one list of them:

    ``ok``
        The procedure ran to completion (every run of it integrated to its end and came to
        rest). A failed static-equilibrium cross-check does not change it: its summary values
        ``static_final_error_m`` and ``rest_mismatch_m`` are NaN and the outcome's message
        starts ``rest check:`` with the reason; the metrics are the run's own.
    ``infeasible``
        The expected failure of a case marked ``expect = "infeasible"``: it raised
        :class:`~micromacro.exceptions.OutOfReach`.
    ``out-of-reach``
        :class:`~micromacro.exceptions.OutOfReach`: the path left the micro arm's reach (or
        neared its singularity) during a run, or at the rest state before t = 0.
    ``singular``
        :class:`~micromacro.exceptions.SingularPartition`: the constraint partition is singular
        (B22 or Mtilde (10)).
    ``diverged``
        :class:`~micromacro.exceptions.Diverged`: the state grew without bound, as the loop's
        DIVERGED check found it (a non-finite coordinate, or a rate beyond
        :data:`~micromacro.simulation.loop.DIVERGENCE_LIMIT`;
        :func:`~micromacro.simulation.loop.is_diverged` applies the same test to a stored
        state). Only this is a stability verdict.
    ``limit-exceeded``
        :class:`~micromacro.exceptions.LimitExceeded`: with ``[limits] positions`` or
        ``velocities`` = "stop", a joint left its URDF limit (the message names joint and time).
    ``unsettled``
        :class:`~micromacro.exceptions.NotAtRest`: a run never came to rest within the longest
        settle (``[rest] max_settle``).
    ``error``
        Anything else: another :class:`~micromacro.exceptions.SimulationError` (the integrator
        failed or stalled, or exceeded its budget, from a finite state; no rest state at t = 0),
        any other :class:`~micromacro.exceptions.MicromacroError` (a bad setting), a case marked
        infeasible that ran to completion, an unexpected exception in a sweep's point, or a
        point lost with its worker (message ``lost: ...``). The message says which.
    """

    OK = "ok"
    """the procedure ran to completion (a failed rest cross-check is a warning in the message)"""
    INFEASIBLE = "infeasible"
    """the expected failure of a case marked ``expect = "infeasible"`` (:class:`~micromacro.exceptions.OutOfReach`)"""
    OUT_OF_REACH = "out-of-reach"
    """the micro arm could not keep the end-effector on the path (:class:`~micromacro.exceptions.OutOfReach`)"""
    SINGULAR = "singular"
    """the constraint partition is singular (:class:`~micromacro.exceptions.SingularPartition`)"""
    DIVERGED = "diverged"
    """the state grew without bound: non-finite, or a rate beyond the divergence limit"""
    UNSETTLED = "unsettled"
    """the arm never came to rest within the settle limit (:class:`~micromacro.exceptions.NotAtRest`)"""
    LIMIT = "limit-exceeded"
    """a joint left its URDF position or velocity limit with ``[limits] positions`` / ``velocities`` = "stop"
    (:class:`~micromacro.exceptions.LimitExceeded`)"""
    ERROR = "error"
    """any other failure (a failed or stalled integration, a bad setting, a point lost with its worker)"""

    @property
    def expected(self) -> bool:
        """True for the statuses a case may end with and still pass: ``ok``, ``infeasible``."""
        return self in (Status.OK, Status.INFEASIBLE)

    @property
    def failed(self) -> bool:
        """True for every status but ``ok`` (a sweep counts these as failed points)."""
        return self is not Status.OK
