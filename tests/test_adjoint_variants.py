"""The implicit-differentiation variants of experiments.benchmarks.adjoint differentiate the same
plant: their value, pullback of a random cotangent (to the parameters, state, input and
disturbance) and push-forward of a random state tangent (where the variant has forward mode: a
custom_vjp has none) equal the library's, which JAX differentiates through the solves, and
central differences (float64; to 1e-10 relative, differences to 1e-6)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.benchmarks import adjoint
from helpers import directional_derivative
from jaxrobot import robots


def _point(robot):
    sc = robots.get(robot).scenario()
    n = sc.state0.shape[0] // 2
    state = sc.state0.at[n:].set(0.3 * jax.random.normal(jax.random.PRNGKey(7), (n,)))
    u = jnp.linspace(-1.0, 2.0, 3) * (10.0 if robot == "ups_pu" else 1.0)
    return sc.plant, sc.plant_params, state, u, jnp.array([0.2, -0.1, 0.05])


def _derivatives(f, w, v, forward: bool):
    """Value, the cotangent w's pullback to (params, state, u, d) and the tangent v's
    push-forward from the state (random projections of the Jacobians: a wrong rule fails them
    almost surely). Run eagerly: op-by-op it takes half the time of compiling the programs."""
    def all_of(p, s, u, d):
        val, pull = jax.vjp(f, p, s, u, d)
        push = jax.jvp(lambda s: f(p, s, u, d), (s,), (v,))[1] if forward else None
        return val, pull(w), push
    return all_of


@pytest.mark.parametrize("robot", ["ups_pu", "rrc"])
def test_implicit_variants_differentiate_the_same_dynamics(robot):
    plant, params, state, u, d = _point(robot)
    f = lambda p, s, u, d: plant.dynamics(p, s, u, d)
    w = jax.random.normal(jax.random.PRNGKey(2), state.shape)
    v = jax.random.normal(jax.random.PRNGKey(1), state.shape)
    ref_val, ref_pull, ref_push = _derivatives(f, w, v, True)(params, state, u, d)
    fd = directional_derivative(lambda s: jax.jit(f)(params, s, u, d), state, v, eps=1e-6)
    np.testing.assert_allclose(ref_push, fd, rtol=1e-6, atol=1e-6 * float(np.abs(fd).max()))
    names = [n for n in adjoint.variants(robot) if n != "direct"]  # "direct" is the library itself
    for name in names:
        with adjoint.installed(robot, adjoint.variants(robot)[name]):
            val, pull, push = _derivatives(f, w, v, not name.endswith("_vjp"))(params, state, u, d)
        np.testing.assert_allclose(val, ref_val, rtol=1e-12, atol=1e-12 * float(jnp.abs(ref_val).max()))
        for a, b in zip(jax.tree.leaves(pull), jax.tree.leaves(ref_pull)):  # params, state, u, d
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10 * float(jnp.abs(b).max() + 1.0), err_msg=name)
        if push is not None:
            np.testing.assert_allclose(push, ref_push, rtol=1e-10, atol=1e-10 * float(jnp.abs(ref_push).max()),
                                       err_msg=f"{name} forward")
        # the pullback against central differences (independent of every rule): w·(J v)
        np.testing.assert_allclose(float(pull[1] @ v), float(w @ fd), rtol=1e-6, err_msg=name)
    assert len(names) == 2
