"""``python -m experiments.benchmarks.ad_floor``: what one gradient costs, in forward rollouts, for the
smallest nonlinear closed loop built like the library's, differentiated seven ways.

Issue #14 asks for one tuning step ≤ 3 forward rollouts of the same batch (r ≤ 3); the library's
closed loops give r = 4.3–7 at the contest's batch 8 in float64 (docs/results/performance.md
§14–16). This benchmark asks how much of that is the platform: JAX's reverse mode on XLA:CPU for a
loop with the library's structure and a fraction of its arithmetic, and how much a hand-written
adjoint buys there.

The loop (float64, ``dt`` = 1 ms, ``lax.scan`` over control steps, ``vmap`` over the batch):

    plant   M(q) q̈ + h(q, q̇) = u, q ∈ R³, with a configuration-dependent SPD M (six entries of
            cos/sin q) solved by the library's unrolled LDLᵀ (:func:`jaxrobot.linalg.solve_spd_entries`),
            RK4 with u held over the step;
    law     u = −K_p e − K_d ė + 0.1 tanh(c ∘ e), e = q − r sin t, ė = q̇ − r cos t,
            θ = (log K_p, log K_d, c) ∈ R⁹ (the tuned parameters);
    loss    the batch mean of the time mean of |e|².

The variants (same values; the gradient of each is checked against ``jax`` before timing):

``jax``       ``jax.value_and_grad`` through everything (the library's way, remat none);
``jax_step``  the same with ``jax.checkpoint`` of the control step (the library's ``remat="step"``);
``implicit``  a ``custom_vjp`` of the acceleration ``a = M⁻¹(u − h)``: ``μ = M⁻¹ ā`` with the same
              factors, then JAX through M's and h's entries only (``ū = μ``, ``(q̄, q̇̄) = −∂(μ·(M a + h))``
              at fixed a, μ) — §9's ``implicit_vjp`` of the 3UPS/PU in miniature;
``packed``    JAX's pullback of the step, its residuals packed into one flat array per step
              (``custom_vjp`` around ``jax.vjp``, ``ravel_pytree``): one stacked buffer in the scan
              instead of one per residual;
``rk4_jax``   a ``custom_vjp`` of the whole control step: the stages recomputed, the RK4 adjoint stage by
              stage and the law's partials written out, each stage's pullback of q̈ by ``jax.vjp``;
``rk4_implicit``  the same with the stage pullback of ``implicit``;
``hand``      the same with the stage pullback written out too (the entries' partials by hand): the whole
              step's adjoint by hand.

``rk4_jax`` → ``rk4_implicit`` → ``hand`` change one thing each, so the steps between them say where a
hand-written adjoint's saving comes from.

Each row: a forward loss and each variant's ``value_and_grad``, compiled apart (compile time
reported), timed interleaved (``block_until_ready``), r = median wall / the forward's median wall,
and the kernels one call launches (:func:`experiments.benchmarks.harness.kernel_launches`).

    python -m experiments.benchmarks.ad_floor                       # batches 8, 64; both compile options
    python -m experiments.benchmarks.ad_floor --batches 8 --options trainer --repeats 5

Writes ``results/ad_floor/metrics.json`` and ``ad_floor.png`` and prints the table.
"""
from __future__ import annotations

import argparse
import os
import time

from experiments.benchmarks.harness import interleaved, kernel_launches, machine_info, max_rel_diff, median, report
from tuning import argtypes as at

VARIANTS = ("jax", "jax_step", "packed", "implicit", "rk4_jax", "rk4_implicit", "hand")
OPTIONS = ("default", "trainer")  # XLA's compile options, or tuning.trainer.compiler_options()
DT = 1e-3
GRAD_TOL = 1e-10  # relative agreement every variant's gradient must have with JAX's


# --------------------------------------------------------------------------------------------------
# The toy closed loop. Entries are scalars per rollout (vmap adds the batch), as in jaxrobot.linalg.


def _entries(q, v):
    """M's six entries (m11, m22, m33, m12, m13, m23), h (3,) and (cos q, sin q)."""
    import jax.numpy as jnp

    c, s = jnp.cos(q), jnp.sin(q)
    m = (2.0 + c[1], 1.5 + 0.3 * c[2], 1.0 + 0.1 * s[0] ** 2, 0.2 * c[0], 0.1 * s[1], 0.05 * c[2])
    h = jnp.stack([9.81 * s[0] + 0.1 * v[1] * v[2], 4.0 * s[1] - 0.2 * v[0] ** 2, s[2] + 0.1 * v[0] * v[1]])
    return m, h, c, s


def _solve(m, b):
    """``M⁻¹ b`` by the library's unrolled LDLᵀ."""
    import jax.numpy as jnp

    from jaxrobot import linalg

    m11, m22, m33, m12, m13, m23 = m
    rows = ((m11, m12, m13), (m12, m22, m23), (m13, m23, m33))
    return jnp.stack(linalg.solve_spd_entries(rows, (b[0], b[1], b[2])))


def accel(q, v, u):
    """``q̈ = M(q)⁻¹ (u − h(q, q̇))`` (3,)."""
    m, h, _, _ = _entries(q, v)
    return _solve(m, u - h)


def _accel_vjp(q, v, u, ab):
    """``(q̄, q̇̄, ū)`` of ``ab · q̈(q, q̇, u)``, by hand: ``μ = M⁻¹ ā``, ``ū = μ``, ``h̄ = −μ``,
    ``M̄ = −μ aᵀ`` (symmetric M: an off-diagonal entry collects both products)."""
    import jax.numpy as jnp

    m, h, c, s = _entries(q, v)
    a = _solve(m, u - h)
    mu = _solve(m, ab)
    g11, g22, g33 = -mu[0] * a[0], -mu[1] * a[1], -mu[2] * a[2]
    g12 = -(mu[0] * a[1] + mu[1] * a[0])
    g13 = -(mu[0] * a[2] + mu[2] * a[0])
    g23 = -(mu[1] * a[2] + mu[2] * a[1])
    hb = -mu
    qb = jnp.stack([g33 * 0.2 * s[0] * c[0] - g12 * 0.2 * s[0] + hb[0] * 9.81 * c[0],
                    -g11 * s[1] + g13 * 0.1 * c[1] + hb[1] * 4.0 * c[1],
                    -g22 * 0.3 * s[2] - g23 * 0.05 * s[2] + hb[2] * c[2]])
    vb = jnp.stack([-hb[1] * 0.4 * v[0] + hb[2] * 0.1 * v[1],
                    hb[0] * 0.1 * v[2] + hb[2] * 0.1 * v[0],
                    hb[0] * 0.1 * v[1]])
    return qb, vb, mu


def _accel_implicit_vjp(q, v, u, ab):
    """Same cotangents by the implicit rule: one more solve, JAX through the entries only."""
    import jax

    m, h, _, _ = _entries(q, v)
    a = _solve(m, u - h)
    mu = _solve(m, ab)

    def work(q, v):  # μ·(M a + h) at fixed a, μ: its gradient is −(q̄, q̇̄)
        m, h, _, _ = _entries(q, v)
        m11, m22, m33, m12, m13, m23 = m
        Ma = (m11 * a[0] + m12 * a[1] + m13 * a[2], m12 * a[0] + m22 * a[1] + m23 * a[2],
              m13 * a[0] + m23 * a[1] + m33 * a[2])
        return sum(mu[i] * (Ma[i] + h[i]) for i in range(3))

    gq, gv = jax.grad(work, argnums=(0, 1))(q, v)
    return -gq, -gv, mu


def _make_accel(rule):
    import jax

    f = jax.custom_vjp(accel)
    f.defvjp(lambda q, v, u: (accel(q, v, u), (q, v, u)), lambda res, ab: rule(*res, ab))
    return f


def _law(theta, x, t, ref):
    import jax.numpy as jnp

    kp, kd = jnp.exp(theta[:3]), jnp.exp(theta[3:6])
    e, ed = x[:3] - ref * jnp.sin(t), x[3:] - ref * jnp.cos(t)
    th = jnp.tanh(theta[6:9] * e)
    return -kp * e - kd * ed + 0.1 * th, (e, ed, kp, kd, th)


def _rk4(acc, x, u):
    """One RK4 step of ``(q̇, q̈)`` with u held; also the stage states y2, y3, y4."""
    import jax.numpy as jnp

    def f(y):
        return jnp.concatenate([y[3:], acc(y[:3], y[3:], u)])

    k1 = f(x)
    y2 = x + 0.5 * DT * k1
    k2 = f(y2)
    y3 = x + 0.5 * DT * k2
    k3 = f(y3)
    y4 = x + DT * k3
    k4 = f(y4)
    return x + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4), (y2, y3, y4)


def plain_step(theta, x, t, ref, acc=accel):
    """One control step: ``(x_next (6,), |e|²)``."""
    import jax.numpy as jnp

    u, (e, *_) = _law(theta, x, t, ref)
    return _rk4(acc, x, u)[0], jnp.sum(e ** 2)


def _jax_accel_vjp(q, v, u, ab):
    """``(q̄, q̇̄, ū)`` of ``ab · q̈(q, q̇, u)`` by ``jax.vjp``."""
    import jax

    return jax.vjp(accel, q, v, u)[1](ab)


def _whole_step(accel_vjp):
    """``custom_vjp`` of the whole control step: RK4 adjoint and law partials by hand, each stage's
    pullback of q̈ by ``accel_vjp(q, v, u, ā) -> (q̄, q̇̄, ū)``."""
    import jax
    import jax.numpy as jnp

    step = jax.custom_vjp(plain_step, nondiff_argnums=(4,))

    def fwd(theta, x, t, ref, acc):
        return plain_step(theta, x, t, ref, acc), (theta, x, t, ref)

    def bwd(acc, res, cts):
        theta, x, t, ref = res
        xb1, cb = cts
        u, (e, ed, kp, kd, th) = _law(theta, x, t, ref)
        _, (y2, y3, y4) = _rk4(acc, x, u)

        def stage(y, kb):  # cotangent of k = (y_v, q̈(y)) back to y, and its ū
            qb, vb, ub = accel_vjp(y[:3], y[3:], u, kb[3:])
            return jnp.concatenate([qb, vb + kb[:3]]), ub

        # x1 = x + dt/6 (k1 + 2k2 + 2k3 + k4), y2 = x + dt/2 k1, y3 = x + dt/2 k2, y4 = x + dt k3
        k1b, k2b, k3b, k4b = DT / 6 * xb1, DT / 3 * xb1, DT / 3 * xb1, DT / 6 * xb1
        yb, ub = stage(y4, k4b)
        xb, k3b = xb1 + yb, k3b + DT * yb
        yb, u3 = stage(y3, k3b)
        xb, k2b = xb + yb, k2b + 0.5 * DT * yb
        yb, u2 = stage(y2, k2b)
        xb, k1b = xb + yb, k1b + 0.5 * DT * yb
        yb, u1 = stage(x, k1b)
        xb, ub = xb + yb, ub + u1 + u2 + u3
        dth = 0.1 * (1.0 - th ** 2)
        thetab = jnp.concatenate([-ub * e * kp, -ub * ed * kd, ub * dth * e])
        eb = ub * (dth * theta[6:9] - kp) + 2.0 * e * cb
        return thetab, xb + jnp.concatenate([eb, -ub * kd]), jnp.zeros_like(t), jnp.zeros_like(ref)

    step.defvjp(fwd, bwd)
    return step


def _packed(fn):
    """``fn`` with JAX's pullback, its residuals (the ``jax.vjp`` closure's floating leaves) raveled into
    one flat array, so that ``lax.scan`` stacks one buffer per step instead of one per residual. The
    closure's structure is static; the forward pass records it for the backward one."""
    import jax
    import jax.numpy as jnp
    from jax.flatten_util import ravel_pytree

    static = {}

    def fwd(*args):
        out, pull = jax.vjp(fn, *args)
        leaves, treedef = jax.tree_util.tree_flatten(pull)
        floating = tuple(jnp.issubdtype(jnp.result_type(x), jnp.floating) for x in leaves)
        flat, unravel = ravel_pytree([x for x, f in zip(leaves, floating) if f])
        static.update(treedef=treedef, floating=floating, unravel=unravel)
        return out, (flat, [x for x, f in zip(leaves, floating) if not f])

    def bwd(res, ct):
        flat, rest = res
        fl, other = iter(static["unravel"](flat)), iter(rest)
        leaves = [next(fl) if f else next(other) for f in static["floating"]]
        return static["treedef"].unflatten(leaves)(ct)

    f = jax.custom_vjp(fn)
    f.defvjp(fwd, bwd)
    return f


def step_fn(variant: str):
    """``step(theta, x, t, ref) -> (x_next, |e|²)`` of a variant."""
    import functools

    import jax

    if variant == "jax":
        return plain_step
    if variant == "jax_step":
        return jax.checkpoint(plain_step)
    if variant == "packed":
        return _packed(lambda theta, x, t, ref: plain_step(theta, x, t, ref))  # no function argument
    if variant == "implicit":
        return functools.partial(plain_step, acc=_make_accel(_accel_implicit_vjp))
    rules = dict(rk4_jax=_jax_accel_vjp, rk4_implicit=_accel_implicit_vjp, hand=_accel_vjp)
    if variant in rules:
        return functools.partial(_whole_step(rules[variant]), acc=accel)
    raise ValueError(f"unknown variant {variant!r}; expected one of {VARIANTS}")


def make_loss(variant: str, steps: int):
    """``loss(theta (9,), x0 (B, 6), ref (B, 3))``: the batch mean of the time mean of |e|²."""
    import jax
    import jax.numpy as jnp

    step = step_fn(variant)

    def rollout(theta, x0, ref):
        _, c = jax.lax.scan(lambda x, t: step(theta, x, t, ref), x0, jnp.arange(steps) * DT)
        return jnp.mean(c)

    return lambda theta, x0, ref: jnp.mean(jax.vmap(rollout, (None, 0, 0))(theta, x0, ref))


def batch_inputs(batch: int, seed: int = 0):
    """``(theta, x0, ref)``: the law's start (K_p = K_d = c = e^0.5 ...) and a random batch."""
    import jax
    import jax.numpy as jnp

    k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
    return (jnp.full(9, 0.5), 0.1 * jax.random.normal(k1, (batch, 6)), 0.1 * jax.random.normal(k2, (batch, 3)))


# --------------------------------------------------------------------------------------------------
# The benchmark.


def _row(batch: int, options: str, steps: int, repeats: int, variants) -> list[dict]:
    import jax

    from tuning import trainer

    copt = trainer.compiler_options() if options == "trainer" else None
    args = batch_inputs(batch)
    calls, info = {}, {}
    for name in ("forward",) + tuple(variants):
        fn = make_loss("jax", steps) if name == "forward" else jax.value_and_grad(make_loss(name, steps))
        t0 = time.perf_counter()
        calls[name] = (jax.jit(fn).lower(*args).compile(copt), args)
        info[name] = dict(compile_s=time.perf_counter() - t0, kernels=kernel_launches(calls[name][0]))
    ref = calls["jax"][0](*args)  # main always times "jax": the reference gradient
    for name in variants:
        info[name]["grad_rel_diff"] = diff = max_rel_diff(calls[name][0](*args)[1], ref[1])
        if not diff <= GRAD_TOL:
            raise RuntimeError(f"variant {name!r}: gradient differs from JAX's by {diff:.3g} relative (> {GRAD_TOL})")
    wall, cpu = interleaved(calls, repeats)
    fwd = median(wall["forward"])
    k_fwd = info["forward"]["kernels"]
    return [dict(batch=batch, options=options, variant=name, wall_s=median(wall[name]), cpu_s=median(cpu[name]),
                 over_forward=median(wall[name]) / fwd, kernels_over_forward=info[name]["kernels"] / k_fwd,
                 **info[name]) for name in calls]


def _plot(rows, path):
    from experiments.common import pyplot

    plt = pyplot()
    groups = sorted({(r["batch"], r["options"]) for r in rows})
    names = [v for v in VARIANTS if any(r["variant"] == v for r in rows)]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    w = 0.8 / max(len(names), 1)
    for j, name in enumerate(names):
        ys = [next((r["over_forward"] for r in rows if (r["batch"], r["options"]) == g and r["variant"] == name), 0.0)
              for g in groups]
        ax.bar([i + (j - (len(names) - 1) / 2) * w for i in range(len(groups))], ys, w, label=name)
    ax.axhline(3.0, color="k", ls="--", lw=1, label="target r = 3")
    ax.set_ylim(0.0, 1.35 * max([3.0] + [r["over_forward"] for r in rows]))  # room for the legend
    ax.set_xticks(range(len(groups)), [f"batch {b}\n{o}" for b, o in groups])
    ax.set_ylabel("value-and-gradient / forward (wall)")
    ax.set_title("Toy 3-DOF closed loop, float64, XLA:CPU")
    ax.legend(fontsize=8, ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(prog="python -m experiments.benchmarks.ad_floor", description=__doc__.split("\n\n")[0])
    ap.add_argument("--batches", type=at.int_list(), default=(8, 64), help="comma list; default 8,64")
    ap.add_argument("--horizon", type=at.finite_positive_float, default=0.5, help="simulated seconds; default 0.5")
    ap.add_argument("--options", type=at.name_list(OPTIONS, allow_empty=False), default=OPTIONS,
                    help="compile options: XLA's defaults and/or the trainer's; default both")
    ap.add_argument("--variants", type=at.name_list(VARIANTS, allow_empty=False), default=VARIANTS,
                    help="comma list; default all")
    ap.add_argument("--repeats", type=at.positive_int, default=15, help="interleaved timed rounds; default 15")
    ap.add_argument("--out", default=os.path.join("results", "ad_floor"))
    args = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    steps = max(1, int(round(args.horizon / DT)))
    variants = list(dict.fromkeys(["jax"] + list(args.variants)))  # JAX's gradient is the reference
    rows = []
    for batch in args.batches:
        for options in args.options:
            print(f"batch {batch}, {options} options: compiling {len(variants) + 1} programs", flush=True)
            rows += _row(batch, options, steps, args.repeats, variants)
    os.makedirs(args.out, exist_ok=True)
    _plot(rows, os.path.join(args.out, "ad_floor.png"))
    lines = ["| batch | options | program | wall [ms] | ÷ forward | kernels (÷ forward) | compile [s] "
             "| gradient vs JAX |", "|---:|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        diff = f"{r['grad_rel_diff']:.1e}" if "grad_rel_diff" in r else "-"
        lines.append(f"| {r['batch']} | {r['options']} | {r['variant']} | {r['wall_s'] * 1e3:.2f} | "
                     f"{r['over_forward']:.2f} | {r['kernels']} ({r['kernels_over_forward']:.2f}) | "
                     f"{r['compile_s']:.1f} | {diff} |")
    metrics = dict(config=dict(horizon=args.horizon, steps=steps, dt=DT, dtype="float64", repeats=args.repeats,
                               n_parameters=9, devices=len(jax.devices())),
                   machine=machine_info(), rows=rows, figure=os.path.join(args.out, "ad_floor.png"))
    print(f"wrote {metrics['figure']}")
    return report(args.out, metrics, lines)


if __name__ == "__main__":
    main()
