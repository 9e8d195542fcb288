"""The tuner's gradient modes (tuning.trainer.value_and_grad) against central
differences of the same closed-loop loss, on short horizons of scenarios U and R."""
import jax
import jax.flatten_util
import numpy as np
import pytest

from helpers import directional_derivative
from jaxrobot import robots
from jaxrobot.scenarios import SamplerConfig
from tuning import objective, problem as P, trainer, transforms


def _setup(robot, controller, horizon, batch=2):
    pr = P.named_problem(robot, controller, sign_eps=1e-2, scenario_kwargs=dict(horizon=horizon))
    spec = robots.get(robot)
    tunable = list(pr.tunable or sorted(pr.constraints))
    b = P.make_batch(pr, jax.random.PRNGKey(3), batch,
                     SamplerConfig(amplitude_scale=(0.5, 1.5), mismatch=0.1, initial_error=spec.initial_error))
    theta = transforms.init_params(pr.base_gains, tunable, pr.constraints)
    norms = {k: 1.0 for k in objective.TERMS}
    weights = objective.LossWeights(ise=1.0, stable=1.0, chatter=1e-3, effort=1e-2)
    loss = trainer.make_loss(pr, weights, trainer.TrainConfig())
    return loss, theta, b, norms


# compiling the forward-mode closed loop dominates (≈ 30 s CPU for U, 60 s for R on a 2-core box)
@pytest.mark.parametrize("robot,controller,horizon", [
    ("ups_pu", "hclsmc_observer", 0.04),
    pytest.param("rrc", "nn_tsmc", 0.03, marks=pytest.mark.slow),
])
def test_forward_mode_gradient_matches_central_differences(robot, controller, horizon):
    loss, theta, batch, norms = _setup(robot, controller, horizon)
    flat, unravel = jax.flatten_util.ravel_pytree(theta)
    f = jax.jit(lambda x: loss(unravel(x), batch, norms)[0])
    (value, _), g = jax.jit(lambda th: trainer.value_and_grad(loss, "forward")(th, batch, norms))(theta)
    g = np.asarray(jax.flatten_util.ravel_pytree(g)[0])
    np.testing.assert_allclose(float(value), float(f(flat)), rtol=1e-12)
    assert np.all(np.isfinite(g)) and np.any(g != 0)
    rng = np.random.default_rng(0)
    # random directions and the coordinate direction of the largest partial derivative
    dirs = [rng.normal(size=flat.size) for _ in range(2)] + [np.eye(flat.size)[int(np.argmax(np.abs(g)))]]
    for v in dirs:
        fd = directional_derivative(f, np.asarray(flat), v, eps=1e-6)
        np.testing.assert_allclose(g @ v, fd, rtol=2e-5, atol=1e-9 * np.max(np.abs(g)))


def test_unknown_grad_mode_raises():
    with pytest.raises(ValueError, match="grad_mode"):
        trainer.check_train_config(trainer.TrainConfig(grad_mode="sideways"))
    with pytest.raises(ValueError, match="grad mode"):
        trainer.value_and_grad(lambda x: (x, {}), "sideways")
