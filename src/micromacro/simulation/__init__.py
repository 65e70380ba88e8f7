"""The closed loop and its integration: the plant's compiled model (``plant``), the rigid-body
engine (``engine``), the compiled kernels composing the parts' models (``kernels``), the
right-hand side (``loop``), the rest state (``equilibrium``) and ``simulate`` (``integrate``)."""

from .engine import Engine, PinocchioEngine
from .equilibrium import closed_loop_equilibrium
from .integrate import closed_loop_poles, initial_state, simulate
from .loop import ClosedLoop, is_diverged

__all__ = [
    "ClosedLoop",
    "Engine",
    "PinocchioEngine",
    "closed_loop_equilibrium",
    "closed_loop_poles",
    "initial_state",
    "is_diverged",
    "simulate",
]
