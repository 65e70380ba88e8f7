"""How a run ended: one status, written as the same string by scenarios, sweeps and the CLI."""

from __future__ import annotations

import enum


class Status(enum.StrEnum):
    """The outcome of a scenario's procedure (a row of a sweep, a case of ``reproduce``).

    The members are strings (``Status.OK == "ok"``, ``json.dumps`` and pandas write ``"ok"``),
    so files written before this enum read the same.
    """

    OK = "ok"
    """the procedure ran to completion"""
    INFEASIBLE = "infeasible"
    """the expected failure of a case marked ``expect = "infeasible"`` (it left the micro arm's reach)"""
    OUT_OF_REACH = "out-of-reach"
    """the micro arm could not keep the end-effector on the path (:class:`~micromacro.exceptions.OutOfReach`)"""
    SINGULAR = "singular"
    """the constraint partition is singular (:class:`~micromacro.exceptions.SingularPartition`)"""
    DIVERGED = "diverged"
    """the integration failed, diverged or stalled (:class:`~micromacro.exceptions.SimulationError`)"""
    UNSETTLED = "unsettled"
    """the arm never came to rest within the settle limit (:class:`~micromacro.exceptions.NotAtRest`)"""
    ERROR = "error"
    """any other failure (a bad setting, an unexpected exception, a point lost with its worker)"""

    @property
    def expected(self) -> bool:
        """True for the statuses a case may end with and still pass: ``ok``, ``infeasible``."""
        return self in (Status.OK, Status.INFEASIBLE)

    @property
    def failed(self) -> bool:
        """True for every status but ``ok`` (a sweep counts these as failed points)."""
        return self is not Status.OK
