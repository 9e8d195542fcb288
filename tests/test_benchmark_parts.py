"""experiments.benchmarks.parts: each variant computes what its name says (float64).

The ``hold`` variant runs the simulator with a free controller; the ``plant`` variant integrates the
plant alone with a scan of its own. Both hold the same input, so they must end in the same state: an
independent check that the open-loop figure is the simulator's plant, and that ``hold`` removes only
the controller."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.benchmarks import closed_loop as cl
from experiments.benchmarks import parts
from jaxrobot.control.base import Observation
from jaxrobot.scenarios import SamplerConfig
from tuning import problem as P


def _run(robot, name, n_steps=20, batch=3):
    pr = cl._problem(robot, parts.ROBOTS[robot][0], n_steps)
    b = P.make_batch(pr, jax.random.PRNGKey(7), batch, SamplerConfig())
    prv, gains, rollouts = parts.variants(robot, pr)[name]
    run, b, _ = cl._layout(dict(layout="vmap"), prv, b, rollouts)
    return jax.jit(run)(gains, b), b.state0


@pytest.mark.parametrize("robot", sorted(parts.ROBOTS))
def test_hold_through_the_simulator_ends_where_the_plant_alone_does(robot):
    (hold_final, _, hold_div), x0 = _run(robot, "hold")
    (plant_final, _, _), _ = _run(robot, "plant")
    assert not np.any(np.asarray(hold_div))
    # same input, RK4 steps and projection; the simulator's scan and the plain one round alike
    np.testing.assert_allclose(np.asarray(plant_final), np.asarray(hold_final), rtol=1e-12, atol=1e-14)
    # and the robot moved (a held input is no equilibrium of a perturbed robot), so the check has teeth
    assert float(np.max(np.abs(np.asarray(hold_final) - np.asarray(x0)))) > 1e-9


@pytest.mark.parametrize("robot", sorted(parts.ROBOTS))
def test_law_and_model_variants_run_and_differ_from_the_closed_loop(robot):
    full = _run(robot, "closed_loop")[0][0]
    for name in ("law", "model"):
        (final, _, div), _ = _run(robot, name)
        assert np.all(np.isfinite(np.asarray(final))) and not np.any(np.asarray(div))
        # a variant that silently ran the full controller would end in the same state
        assert float(np.max(np.abs(np.asarray(final) - np.asarray(full)))) > 1e-9, name


def test_model_controller_returns_the_holding_input():
    scen = cl._problem("ups_pu", "hclsmc_observer", 5).scenario
    y, yd = scen.plant.output(scen.model_params, scen.state0)
    model_fn = lambda y, yd: scen.plant.control_model(scen.model_params, y, yd)
    o = Observation(t=jnp.zeros(()), y=y, yd=yd, ref=scen.reference(jnp.zeros(())))
    u, _, info = parts.model_controller().step(None, (), o, model_fn, 1e-3)
    m = model_fn(y, yd)
    np.testing.assert_allclose(np.asarray(m.B @ u), np.asarray(m.h), rtol=1e-12, atol=1e-12)
    assert set(info) == {"s", "F", "d_hat"}
    u_held = parts.hold_controller().init(None, o, model_fn)
    np.testing.assert_allclose(np.asarray(u_held), np.asarray(u), rtol=1e-14)


def test_main_writes_every_variant(tmp_path):
    m = parts.main(["--robots", "ups_pu", "--batch", "4", "--steps", "5", "--layout", "vmap", "--repeats", "1",
                    "--dtype", "float64", "--host-devices", "1", "--out", str(tmp_path)])
    rows = m["robots"]["ups_pu"]["variants"]
    assert list(rows) == list(parts.VARIANTS)
    for v in rows.values():
        assert v["steps_per_s"] > 0 and v["finite_fraction"] == 1.0
    assert (tmp_path / "metrics.json").exists() and (tmp_path / "parts.png").exists()
