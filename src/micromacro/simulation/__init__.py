"""The closed loop and its integration: the constants' table (``constants``), the rigid-body
engine (``engine``), the compiled kernels, the right-hand side (``loop``), the rest state
(``equilibrium``) and ``simulate`` (``integrate``)."""

from .engine import Engine, PinocchioEngine
from .equilibrium import closed_loop_equilibrium
from .integrate import closed_loop_poles, initial_state, simulate
from .loop import ClosedLoop, is_diverged, loop_constants

__all__ = [
    "ClosedLoop",
    "Engine",
    "PinocchioEngine",
    "closed_loop_equilibrium",
    "closed_loop_poles",
    "initial_state",
    "is_diverged",
    "loop_constants",
    "simulate",
]
