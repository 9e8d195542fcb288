"""The implicit-differentiation variants of experiments.benchmarks.adjoint differentiate the same
plant: their primal, reverse- and forward-mode Jacobians of the state derivative equal the
library's (which JAX differentiates through the solves; forward mode where the variant has one)
and central differences (float64;
Jacobians to 1e-10 of their largest entry, differences to 1e-6)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.benchmarks import adjoint
from helpers import directional_derivative
from jaxrobot import robots


def _point(robot):
    sc = robots.get(robot).scenario()
    key = jax.random.PRNGKey(7)
    n = sc.state0.shape[0] // 2
    state = sc.state0.at[n:].set(0.3 * jax.random.normal(key, (n,)))
    u = jnp.linspace(-1.0, 2.0, 3) * (10.0 if robot == "ups_pu" else 1.0)
    d = jnp.array([0.2, -0.1, 0.05])
    return sc.plant, sc.plant_params, state, u, d


@pytest.mark.parametrize("robot", ["ups_pu", "rrc"])
def test_implicit_variants_differentiate_the_same_dynamics(robot):
    plant, params, state, u, d = _point(robot)
    f = lambda p, s, u, d: plant.dynamics(p, s, u, d)
    ref_val = f(params, state, u, d)
    ref = jax.jacrev(f, argnums=(1, 2, 3))(params, state, u, d)
    ref_p = jax.jacrev(f)(params, state, u, d)
    scale = max(float(jnp.abs(a).max()) for a in jax.tree.leaves(ref))
    checked = 0
    for name, fn in adjoint.variants(robot).items():
        with adjoint.installed(robot, fn):
            val = jax.jit(f)(params, state, u, d)
            # a custom_vjp has no forward mode (JAX refuses it)
            for jac in (jax.jacrev,) if name.endswith("_vjp") else (jax.jacrev, jax.jacfwd):
                got = jax.jit(jac(f, argnums=(1, 2, 3)))(params, state, u, d)
                for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(ref)):
                    np.testing.assert_allclose(a, b, rtol=0, atol=1e-10 * scale, err_msg=f"{name} {jac.__name__}")
            got_p = jax.jit(jax.jacrev(f))(params, state, u, d)  # the inertia parameters' cotangents too
            for a, b in zip(jax.tree.leaves(got_p), jax.tree.leaves(ref_p)):
                np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * float(jnp.abs(b).max() + 1.0), err_msg=name)
            np.testing.assert_allclose(val, ref_val, rtol=1e-12, atol=1e-12 * float(jnp.abs(ref_val).max()))
            # an independent check of the implicit rule: central differences along one direction
            v = jax.random.normal(jax.random.PRNGKey(1), state.shape)
            fd = directional_derivative(lambda s: f(params, s, u, d), state, v, eps=1e-6)
            jv = jax.jacrev(lambda s: f(params, s, u, d))(state) @ v
            np.testing.assert_allclose(jv, fd, rtol=1e-6, atol=1e-6 * float(np.abs(fd).max()), err_msg=name)
            checked += 1
    assert checked == 3
