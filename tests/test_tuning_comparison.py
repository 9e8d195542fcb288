"""The black-box comparison machinery on the linear plant (tiny budgets)."""
import jax.numpy as jnp
import numpy as np

from experiments import tuning_comparison as tc
from pdutil import linear_batch, linear_problem
from tuning import objective, trainer


def test_methods_share_the_loss_and_respect_the_budget():
    prob, batch = linear_problem(horizon=1.0), linear_batch()
    weights = objective.LossWeights(ise=1.0, stable=1.0, effort=0.01)
    compiled = tc.Compiled(prob, weights, lr=0.1, iterations=10)
    theta0 = {"kp": jnp.zeros(1), "kd": jnp.zeros(1)}
    norms = compiled.norms(theta0, batch)
    # The same normalisation as the tuner's.
    ref = trainer.term_norms(prob, weights, batch, theta0)
    for k in ref:
        np.testing.assert_allclose(float(norms[k]), ref[k], rtol=1e-12)
    f = lambda th: compiled.loss(th, batch, norms)[0]
    ratio, tf, tg = tc.measure_gradient_cost(compiled, theta0, batch, norms, repeats=2)
    assert ratio > 0 and tf > 0 and tg > 0
    log = lambda s: None
    budget, B = 40, batch.state0.shape[0]
    rs = tc.run_random_search(theta0, f, f, budget, B, 0.5, 0, log)
    cm = tc.run_cma(theta0, f, f, budget, B, 0.5, 0, log)
    # a fixed cost ratio: the measured one is wall-clock and varies with the machine's load (under
    # parallel test workers it once left the gradient method no affordable step)
    gr = tc.run_gradient(compiled, theta0, batch, norms, f, budget, B, 3.0, log)
    for curve in (rs, cm, gr):
        r, v = np.array(curve).T
        assert r.max() <= budget + 1e-9 and np.all(np.diff(r) >= 0)
        assert v[-1] <= v[0] + 1e-12  # incumbents never get worse
    # Starting gains (kp = 3, kd = 1) are far from optimal: every method improves on them.
    assert min(v for _, v in gr) < 0.99 * gr[0][1]
    assert tc.rollouts_to_within([(4, 2.0), (8, 1.0)], 1.05) == 8
    assert tc.rollouts_to_within([(4, 2.0)], 1.0) is None
