"""What the rest of the toolkit knows about a robot: one :class:`RobotSpec`.

A spec bundles the plant protocol with everything that used to be keyed by a
robot's name in several places: default parameters, reference scenario(s),
names and units of the controlled coordinates and of the actuators, actuator
limits, the nominal disturbance amplitude and the default initial-error and
measurement-noise levels of the robustness samplers, and the default gains of
every controller that has been designed for the robot.

Specs are static (functions and Python numbers, hashable where it matters);
the parameter pytrees they return are the traced data, as in MJX's
model/data split. Look one up with :func:`jaxrobot.robots.get`.
"""
from __future__ import annotations

from typing import Any, Callable, Mapping, NamedTuple, Optional

import numpy as np

Array = Any


class RobotSpec(NamedTuple):
    """A robot, as the simulator, the controllers, tuning and Monte-Carlo see it.

    Fields (n = number of controlled coordinates = number of actuators):
      name: registry name, e.g. ``"ups_pu"``.
      description: one line for listings and CLI help.
      plant: the :class:`jaxrobot.plant.Plant` protocol of the true robot.
      default_params: ``() -> params``, the reference parameters (no friction
        unless the robot's reference carries it).
      scale_inertia: ``(params, factor) -> params``, every mass and inertia × factor.
      scenarios: ``{name: factory(**overrides) -> Scenario}``; the first entry
        is the robot's reference scenario.
      coordinates, coordinate_units: names and units of ``y`` (n each).
      actuators, actuator_unit: names of the inputs (n) and their unit.
      actuator_limit: ``|u_i| ≤ limit_i`` (n,), in ``actuator_unit``.
      disturbance_amplitude: (n,) nominal amplitude of the generalized
        disturbance that the robustness samplers scale.
      initial_error: half-width of the uniform initial error of ``y`` (scalar).
      noise_std: (std of y, std of ẏ) of the default measurement noise.
      error_scale, effort_scale: scales that make the tuning loss dimensionless
        (per coordinate / per input, scalar or (n,)).
      gains: ``{controller name: () -> gains}``, the hand-tuned defaults.
      inverse_kinematics: optional ``(params, y) -> actuated joint values``.
      forward_dynamics: optional ``(params, y, ẏ, u, d=None) -> ÿ`` (n,).
      effort_budget: the peak-input budget (n,) the hand-tuned gains were designed
        under (a design rule, below the drive's ``actuator_limit``); empty = the limit.
      heldout_scenario: name of a scenario (in ``scenarios``) with a second
        reference trajectory that tuning never trains on (out-of-distribution
        held-out set); None if the robot has none.
    """

    name: str
    description: str
    plant: Any
    default_params: Callable[[], Any]
    scale_inertia: Callable[[Any, Array], Any]
    scenarios: Mapping[str, Callable[..., Any]]
    coordinates: tuple
    coordinate_units: tuple
    actuators: tuple
    actuator_unit: str
    actuator_limit: tuple
    disturbance_amplitude: tuple
    initial_error: float
    noise_std: tuple
    error_scale: Any = 1.0
    effort_scale: Any = 1.0
    gains: Mapping[str, Callable[[], Any]] = {}
    inverse_kinematics: Optional[Callable[..., Array]] = None
    forward_dynamics: Optional[Callable[..., Array]] = None
    effort_budget: tuple = ()
    heldout_scenario: Optional[str] = None

    @property
    def n(self) -> int:
        """Number of controlled coordinates (= actuators)."""
        return len(self.coordinates)

    @property
    def reference_scenario(self) -> str:
        return next(iter(self.scenarios))

    def scenario(self, name: Optional[str] = None, **overrides):
        """The scenario ``name`` (default: the reference one) with keyword overrides."""
        name = self.reference_scenario if name is None else name
        if name not in self.scenarios:
            raise ValueError(f"robot {self.name!r} has no scenario {name!r}; known: {list(self.scenarios)}")
        return self.scenarios[name](**overrides)

    def controllers(self) -> tuple:
        """Controllers with default gains for this robot."""
        return tuple(self.gains)

    def default_gains(self, controller: str):
        """The hand-tuned gains of ``controller`` for this robot; ``ValueError`` if it has none."""
        if controller not in self.gains:
            raise ValueError(f"controller {controller!r} has no default gains for robot {self.name!r}; "
                             f"it has: {list(self.gains)}")
        return self.gains[controller]()

    def limits(self) -> np.ndarray:
        """Actuator limits as a float array (n,)."""
        return np.asarray(self.actuator_limit, dtype=float)

    def budget(self) -> np.ndarray:
        """The design peak-input budget (n,): ``effort_budget``, or the actuator limit if none is given."""
        return np.asarray(self.effort_budget or self.actuator_limit, dtype=float)


def check_spec(spec: RobotSpec) -> None:
    """Raise ``ValueError`` naming the first inconsistent field of a spec."""
    n = len(spec.coordinates)
    if not spec.name or not isinstance(spec.name, str):
        raise ValueError(f"robot name must be a non-empty string, got {spec.name!r}")
    for field in ("coordinate_units", "actuators", "actuator_limit", "disturbance_amplitude"):
        if len(getattr(spec, field)) != n:
            raise ValueError(f"robot {spec.name!r}: {field} must have {n} entries (one per coordinate), "
                             f"got {len(getattr(spec, field))}")
    limits = np.asarray(spec.actuator_limit, dtype=float)
    if not np.all(limits > 0):
        raise ValueError(f"robot {spec.name!r}: actuator limits must be > 0 (use inf for none), got {limits}")
    if len(spec.noise_std) != 2:
        raise ValueError(f"robot {spec.name!r}: noise_std must be (std of y, std of ẏ), got {spec.noise_std!r}")
    if not spec.scenarios:
        raise ValueError(f"robot {spec.name!r} needs at least one scenario")
    if spec.effort_budget and (len(spec.effort_budget) != n or np.any(spec.budget() <= 0)):
        raise ValueError(f"robot {spec.name!r}: effort_budget must have {n} entries > 0, got {spec.effort_budget!r}")
    if spec.heldout_scenario is not None and spec.heldout_scenario not in spec.scenarios:
        raise ValueError(f"robot {spec.name!r}: heldout_scenario {spec.heldout_scenario!r} is not one of "
                         f"its scenarios {list(spec.scenarios)}")
