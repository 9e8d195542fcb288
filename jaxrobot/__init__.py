"""jaxrobot: differentiable dynamics and sliding-mode control of parallel robots in JAX."""
from jaxrobot import plant, sim
from jaxrobot.control.base import Controller, Observation, Reference
from jaxrobot.plant import ControlModel, Plant
from jaxrobot.sim import SimConfig, Trajectory, check_simulation, simulate

__all__ = [
    "Controller", "ControlModel", "Observation", "Plant", "Reference", "SimConfig",
    "Trajectory", "check_simulation", "simulate", "plant", "sim",
]
__version__ = "0.1.0"
