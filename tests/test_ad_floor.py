"""experiments.benchmarks.ad_floor: every variant of the toy loop's adjoint gives JAX's
gradient (to 1e-12 relative) and central differences' (to 1e-6); the benchmark refuses a variant
whose gradient is wrong, and writes its table, figure and metrics."""
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.benchmarks import ad_floor as A
from helpers import assert_close, directional_derivative


@pytest.mark.parametrize("seed", range(4))
def test_hand_written_acceleration_pullback_equals_jax_vjp(seed):
    k = jax.random.split(jax.random.PRNGKey(seed), 4)
    q, v, u, ab = (2.0 * jax.random.normal(ki, (3,)) for ki in k)
    _, pull = jax.vjp(A.accel, q, v, u)
    want = pull(ab)
    assert_close(A._accel_vjp(q, v, u, ab), want, rtol=1e-12, what="hand pullback")
    assert_close(A._accel_implicit_vjp(q, v, u, ab), want, rtol=1e-12, what="implicit pullback")


@pytest.mark.parametrize("variant", ["jax_step", "packed", "implicit", "rk4_jax", "rk4_implicit", "hand"])
def test_closed_loop_gradient_of_every_variant_matches_jax_and_central_differences(variant):
    theta, x0, ref = A.batch_inputs(3, seed=2)
    theta = theta + 0.3 * jax.random.normal(jax.random.PRNGKey(5), (9,))  # away from the symmetric start
    x0 = 10.0 * x0  # large enough that the nonlinear terms matter
    want = jax.jit(jax.grad(A.make_loss("jax", 60)))(theta, x0, ref)
    loss = jax.jit(A.make_loss(variant, 60))
    got = jax.jit(jax.grad(loss))(theta, x0, ref)
    assert_close(got, want, rtol=1e-12, what=variant)
    d = jax.random.normal(jax.random.PRNGKey(9), (9,))
    # the loss (≈ 2.3) is mostly the initial error, its derivative ≈ 3e-5: steps of 1e-4 keep
    # round-off (ε|f|/h ≈ 5e-12) and truncation below 1e-6 of it
    fd = directional_derivative(lambda th: loss(th, x0, ref), theta, d, eps=1e-4)
    np.testing.assert_allclose(float(jnp.dot(got, d)), float(fd), rtol=1e-6)


def test_unknown_variant_is_refused():
    with pytest.raises(ValueError, match="unknown variant"):
        A.step_fn("forward_mode")


def test_benchmark_writes_rows_figure_and_metrics(tmp_path):
    out = str(tmp_path / "ad_floor")
    m = A.main(["--batches", "2", "--horizon", "0.004", "--repeats", "1", "--options", "trainer",
                "--variants", "hand", "--out", out])
    assert [r["variant"] for r in m["rows"]] == ["forward", "jax", "hand"]
    hand = m["rows"][-1]
    assert hand["grad_rel_diff"] <= A.GRAD_TOL and hand["over_forward"] > 0
    assert m["config"]["steps"] == 4
    assert os.path.getsize(os.path.join(out, "ad_floor.png")) > 0
    with open(os.path.join(out, "metrics.json")) as f:
        assert json.load(f)["rows"][1]["variant"] == "jax"


def test_benchmark_stops_on_a_wrong_adjoint(tmp_path, monkeypatch):
    right = A._accel_vjp

    def wrong(q, v, u, ab):  # the hand rule with its ū off by 1 %
        qb, vb, mu = right(q, v, u, ab)
        return qb, vb, 1.01 * mu

    monkeypatch.setattr(A, "_accel_vjp", wrong)
    with pytest.raises(RuntimeError, match="'hand': gradient differs"):
        A.main(["--batches", "2", "--horizon", "0.004", "--repeats", "1", "--options", "trainer",
                "--variants", "hand", "--out", str(tmp_path)])
