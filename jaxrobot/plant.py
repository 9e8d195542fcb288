"""The plant protocol shared by every robot, the simulator and the controllers.

A plant is a NamedTuple of pure functions (static, hashable) that all take a
parameter pytree first, in the spirit of MJX's static-model / dynamic-data split:
the functions say *what* the robot is, the parameter pytree says *which* robot
(masses, lengths, friction; traced, so it can be vmapped and differentiated).

The true plant and the controller's nominal model use the same functions with
different parameter pytrees (e.g. masses scaled by 0.9 for scenario U).

Shapes: ``state`` is the plant's own state vector (n_s,), the controlled
coordinates ``y`` and their rates are (n_y,), the input ``u`` is (n_u,) with
n_u == n_y for every robot here, the generalized disturbance ``d`` is (n_y,).
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

from jaxrobot import linalg

from jaxrobot import results

Array = Any
Params = Any


class ControlModel(NamedTuple):
    """Nominal control model ``M(y) ÿ + h(y, ẏ) = B(y) u`` at one point.

    M: (n, n) SPD mass matrix; h: (n,) bias (Coriolis, gravity, modelled
    friction); B: (n, n) input matrix (Jᵀ for the 3UPS/PU, I for the 3-RRC).
    """

    M: Array
    h: Array
    B: Array


class Plant(NamedTuple):
    """Protocol of a simulated robot.

    dynamics(params, state, u, d) -> state_dot
        True-plant state derivative under input u (n_y,) and the generalized
        disturbance d (n_y,) acting in the controlled coordinates
        (``M ÿ + h = B u + d``). Unmodelled effects (friction) live in
        ``params`` and are the plant's business.
    output(params, state) -> (y, yd)
        Controlled coordinates and their rates, each (n_y,).
    control_model(params, y, yd) -> ControlModel
        The nominal model in the controlled coordinates.
    init_state(params, y, yd) -> state
        A consistent plant state with the given controlled coordinates/rates.
    extras(params, state, u, d) -> dict[str, Array]
        Quantities recorded in the trajectory at each control instant
        (constraint forces, residuals, ...); ``{}`` if none.
    project(params, state) -> state
        Applied after every control period (e.g. drift projection onto the
        constraint manifold); identity for plants that need none.
    health(params, state) -> results.Health
        Bool flags (True = violated) of workspace, stroke, near-singular
        actuation and failed kinematics at one state, evaluated by the
        simulator at every control instant (``jaxrobot.results``); the
        default flags nothing.
    """

    dynamics: Callable[..., Array]
    output: Callable[..., tuple[Array, Array]]
    control_model: Callable[..., ControlModel]
    init_state: Callable[..., Array]
    extras: Callable[..., dict] = lambda params, state, u, d: {}
    project: Callable[..., Array] = lambda params, state: state
    health: Callable[..., results.Health] = results.all_fine


def apply_input_matrix_inverse(model: ControlModel, F: Array) -> Array:
    """``u = B⁻¹ F``: the actuator inputs that realise the generalized force F (unrolled LU, no LAPACK)."""
    return linalg.solve(model.B, F)
