"""``python -m experiments.benchmarks.parts``: what the throughput rows' closed loops cost, part by part.

Issue #14 asks for the scenario-U closed loop (3UPS/PU, HCLSMC + observer, RK4, float32, batch
1024) at ≥ 2e6 robot-steps/s on two cores and the scenario-R one (3-RRC, NN-TSMC) at ≥ 5e5. This
benchmark runs the benchmark's throughput row with its parts taken away one at a time, in the row's
own layout, so that each figure is an upper bound on what making the removed parts cheaper could
buy. Variants, each through the simulator (:func:`jaxrobot.sim.simulate`) unless said:

``closed_loop``  the throughput row: the scenario's controller and gains;
``law``          the same law without its estimator: HCLSMC without the disturbance observer, NN-TSMC
                 without the RBF network (``use_network=False``; K̂ still adapts);
``model``        a controller that evaluates the nominal model at every measurement and returns
                 ``u = B⁻¹h`` (what any model-based law pays before its own arithmetic), through
                 :func:`jaxrobot.linalg.materialise`: without it XLA:CPU fuses the whole model into
                 each RK4 stage that reads ``u`` and this variant ran slower than ``law`` (1.7× on the
                 3UPS/PU; the real laws' ``u`` is computed once either way: 1.05× and 0.92× with it);
``hold``         a controller that returns the first instant's ``u = B⁻¹h``, held: the simulator
                 (measurement, drive, RK4, drift projection, divergence check, health flags) and the
                 plant with a controller that costs nothing;
``plant``        no simulator: a ``lax.scan`` of the plant's RK4 step (and the 3-RRC's drift projection)
                 at the same held input, the plant alone.

Every variant computes the same perturbed robots (``tuning.problem.make_batch``, the row's sampler)
in the row's layout (``closed_loop._layout``; ``sharded`` = one CPU device per core, ``lax.map``
chunks, the unrolled RK4, as ``python -m experiments.benchmarks`` runs its best row), compiled with
the toolkit's options (:func:`jaxrobot.sim.compiler_options`) and timed interleaved after a warm call
(``block_until_ready``), compile time apart. The table gives robot-steps/s (median wall), the wall
nanoseconds per robot-step and each variant's rate as a fraction of the target.

    python -m experiments.benchmarks.parts
    python -m experiments.benchmarks.parts --robots ups_pu --batch 1024 --steps 100 --repeats 9

Writes ``results/parts/metrics.json`` and ``results/parts/parts.png`` and prints the table.
"""
from __future__ import annotations

import argparse
import os
import time

from tuning import argtypes as at

VARIANTS = ("closed_loop", "law", "model", "hold", "plant")
ROBOTS = {  # robot -> (controller of the throughput row, issue #14's target in robot-steps/s)
    "ups_pu": ("hclsmc_observer", 2e6),
    "rrc": ("nn_tsmc", 5e5),
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m experiments.benchmarks.parts", description=__doc__.split("\n")[0])
    p.add_argument("--robots", type=at.name_list(tuple(ROBOTS)), default=tuple(ROBOTS),
                   help="comma list of robots (their throughput row's controller); default %(default)s")
    p.add_argument("--batch", type=at.positive_int, default=1024, help="rollouts; default %(default)s")
    p.add_argument("--steps", type=at.positive_int, default=100, help="control steps (1 ms); default %(default)s")
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    p.add_argument("--layout", choices=("sharded", "vmap"), default="sharded",
                   help="the throughput row's layout (experiments.benchmarks --layouts); default %(default)s")
    p.add_argument("--chunk", type=at.positive_int, default=256,
                   help="rollouts per lax.map chunk on each device (sharded); default %(default)s")
    p.add_argument("--host-devices", type=at.host_devices, default="auto",
                   help="CPU devices ('auto' = one per core); default %(default)s")
    p.add_argument("--repeats", type=at.positive_int, default=7, help="interleaved timed rounds; default %(default)s")
    p.add_argument("--out", type=at.output_dir, default=os.path.join("results", "parts"))
    return p


def _zero_info(obs):
    import jax.numpy as jnp

    z = jnp.zeros_like(obs.y)
    return dict(s=z, F=z, d_hat=z)


def model_controller():
    """A :class:`Controller` returning ``u = B(y)⁻¹ h(y, ẏ)`` of the nominal model at each measurement
    (computed once: :func:`jaxrobot.linalg.materialise`)."""
    from jaxrobot import linalg
    from jaxrobot import plant as plant_lib
    from jaxrobot.control.base import Controller

    def step(gains, state, obs, model_fn, dt):
        model = model_fn(obs.y, obs.yd)
        (u,) = linalg.materialise(plant_lib.apply_input_matrix_inverse(model, model.h))
        return u, state, _zero_info(obs)

    return Controller(init=lambda gains, obs, model_fn: (), step=step, validate=lambda gains: None)


def hold_controller():
    """A :class:`Controller` returning the first instant's ``u = B⁻¹h``, held (its state)."""
    from jaxrobot import plant as plant_lib
    from jaxrobot.control.base import Controller

    def init(gains, obs, model_fn):
        model = model_fn(obs.y, obs.yd)
        return plant_lib.apply_input_matrix_inverse(model, model.h)

    return Controller(init=init, step=lambda gains, state, obs, model_fn, dt: (state, state, _zero_info(obs)),
                      validate=lambda gains: None)


def law_variant(robot: str, pr):
    """``(controller, gains)``: the throughput row's law without its estimator."""
    from jaxrobot.control import hclsmc, nn_tsmc

    if robot == "ups_pu":
        return hclsmc.hclsmc(observer=False), hclsmc.controller_gains(pr.base_gains)
    return nn_tsmc.nn_tsmc(sign_eps=None, use_network=False), pr.base_gains


def open_loop(pr, gains, b):
    """``(final state, zeros, False)`` of every rollout of ``b``: the plant alone, RK4 steps (and the
    plant's projection) at the nominal model's holding input of the first instant."""
    import jax
    import jax.numpy as jnp

    from jaxrobot import plant as plant_lib
    from jaxrobot import sim
    from tuning import problem as P

    del gains
    s = pr.scenario
    cfg = s.config
    dt, sub = float(cfg.dt), int(cfg.substeps)
    h = dt / sub
    integrate = sim.rk4_step if cfg.unroll_rk4 else sim.rk4_step_rolled

    def one(p, x0, dist):
        y0, yd0 = s.plant.output(p, x0)
        m = s.plant.control_model(s.model_params, y0, yd0)
        u = plant_lib.apply_input_matrix_inverse(m, m.h)

        def step(x, k):
            t = k * dt
            f = lambda tau, z: s.plant.dynamics(p, z, u, dist(tau))
            for i in range(sub):
                x = integrate(f, x, t + i * h, h)
            return s.plant.project(p, x), None

        return jax.lax.scan(step, x0, jnp.arange(cfg.n_steps, dtype=x0.dtype))[0]

    pp, axes = P.unbatched_params(b), P.params_axes(b)
    final = jax.vmap(one, in_axes=(axes, 0, 0))(pp, b.state0, b.disturbance)
    B = final.shape[0]
    return final, jnp.zeros((B,), final.dtype), jnp.zeros((B,), bool)


def variants(robot: str, pr):
    """``{variant: (problem, gains, rollouts or None)}`` (None: the closed loop of ``closed_loop._layout``)."""
    law, law_gains = law_variant(robot, pr)
    return dict(
        closed_loop=(pr, pr.base_gains, None),
        law=(pr._replace(controller=law, base_gains=law_gains), law_gains, None),
        model=(pr._replace(controller=model_controller()), pr.base_gains, None),
        hold=(pr._replace(controller=hold_controller()), pr.base_gains, None),
        plant=(pr, pr.base_gains, open_loop),
    )


def main(argv=None) -> dict:
    args = build_parser().parse_args(argv)
    from jaxrobot import montecarlo as mc

    mc.force_host_devices(args.host_devices)  # before JAX's backend starts
    import jax
    import numpy as np

    jax.config.update("jax_enable_x64", args.dtype == "float64")
    import jax.numpy as jnp

    from experiments.benchmarks import closed_loop as cl
    from experiments.benchmarks.harness import hlo_counts, interleaved, machine_info, report
    from jaxrobot import sim
    from jaxrobot.scenarios import SamplerConfig
    from tuning import problem as P

    opts = sim.compiler_options()
    load_before = os.getloadavg()
    spec = dict(layout=args.layout, chunk=args.chunk)
    calls, compile_s, kernels, finite, chunks = {}, {}, {}, {}, {}
    for robot in args.robots:
        pr = cl._problem(robot, ROBOTS[robot][0], args.steps)
        batch = P.make_batch(pr, jax.random.PRNGKey(args.batch), args.batch, SamplerConfig())
        for name, (prv, gains, rollouts) in variants(robot, pr).items():
            run, b, chunks[robot] = cl._layout(spec, prv, batch, rollouts)
            t0 = time.perf_counter()
            compiled = jax.jit(run).lower(gains, b).compile(compiler_options=opts)
            compile_s[(robot, name)] = time.perf_counter() - t0
            kernels[(robot, name)] = hlo_counts(compiled)["body_kernels"]
            calls[(robot, name)] = (compiled, (gains, b))
            final = compiled(gains, b)[0]
            finite[(robot, name)] = float(jnp.mean(jnp.all(jnp.isfinite(final), axis=1)))
            print(f"compiled {robot} {name} in {compile_s[(robot, name)]:.1f} s", flush=True)
    wall, cpu = interleaved(calls, args.repeats)
    steps = args.batch * args.steps
    results = {}
    for robot in args.robots:
        target = ROBOTS[robot][1]
        rows = {}
        for name in VARIANTS:
            w, c = float(np.median(wall[(robot, name)])), float(np.median(cpu[(robot, name)]))
            rows[name] = dict(wall_median_s=w, wall_min_s=float(min(wall[(robot, name)])), cpu_median_s=c,
                              steps_per_s=steps / w, steps_per_cpu_s=steps / c, ns_per_robot_step=1e9 * w / steps,
                              cpu_ns_per_robot_step=1e9 * c / steps, fraction_of_target=steps / w / target,
                              fraction_of_closed_loop_time=w / float(np.median(wall[(robot, "closed_loop")])),
                              compile_s=compile_s[(robot, name)], body_kernels=kernels[(robot, name)],
                              finite_fraction=finite[(robot, name)])
        results[robot] = dict(controller=ROBOTS[robot][0], target_steps_per_s=target, chunk=chunks[robot],
                              variants=rows)
    metrics = dict(batch=args.batch, n_steps=args.steps, dtype=args.dtype, layout=args.layout,
                   devices=len(jax.devices()), repeats=args.repeats, compiler_options=opts, robots=results,
                   machine=machine_info(), load_before=load_before, load_after=os.getloadavg())
    lines = [f"closed loops with parts removed: batch {args.batch} x {args.steps} steps, {args.dtype}, layout "
             f"{args.layout} ({len(jax.devices())} CPU devices), {args.repeats} interleaved rounds (medians); "
             f"load {load_before[0]:.1f} -> {metrics['load_after'][0]:.1f}", "",
             "| robot (controller) | variant | robot-steps/s | wall ns per robot-step | × target | share of the closed loop's time | kernels per step | compile [s] |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for robot, r in results.items():
        for name, v in r["variants"].items():
            lines.append(f"| {robot} ({r['controller']}) | {name} | {v['steps_per_s']:.3g} | {v['ns_per_robot_step']:.0f} "
                         f"| {v['fraction_of_target']:.2f} | {v['fraction_of_closed_loop_time']:.2f} "
                         f"| {v['body_kernels']} | {v['compile_s']:.1f} |")
    report(args.out, metrics, lines)
    _figure(args.out, results, args)
    return metrics


def _figure(out_dir: str, results: dict, args) -> None:
    from experiments.common import pyplot, save_figure

    plt = pyplot()
    fig, axes = plt.subplots(1, len(results), figsize=(5 * len(results), 3.8), squeeze=False)
    for ax, (robot, r) in zip(axes[0], results.items()):
        rates = [r["variants"][v]["steps_per_s"] for v in VARIANTS]
        ax.barh(range(len(VARIANTS)), rates, color="tab:blue")
        ax.axvline(r["target_steps_per_s"], color="tab:red", ls="--", label="issue #14 target")
        ax.set_yticks(range(len(VARIANTS)), VARIANTS)
        ax.invert_yaxis()
        ax.set_xlabel("robot-steps/s (median wall)")
        ax.set_title(f"{robot} ({r['controller']}), batch {args.batch}, {args.dtype}")
        ax.legend(loc="lower right")
        ax.grid(True, axis="x", alpha=0.3)
    save_figure(fig, os.path.join(out_dir, "parts.png"))


if __name__ == "__main__":
    main()
