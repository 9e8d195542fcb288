"""``python -m experiments.benchmark``: the toolkit beside its peers, in one run, on one machine.

    python -m experiments.benchmark                 # everything (~10 min on 2 quiet cores)
    python -m experiments.benchmark --quick         # smoke test of every section (small sizes)
    python -m experiments.benchmark --sections throughput,mujoco

Sections (each configuration runs in its own subprocess, so that float32 and
float64 never share a process and peak RSS belongs to one configuration):

throughput
    Closed-loop rollouts of scenario U (3UPS/PU, ``hclsmc_observer``) and
    scenario R (3-RRC, ``nn_tsmc``): ``vmap`` over a perturbed batch
    (``tuning.problem.make_batch``, default sampler) of ``simulate`` (control
    period 1 ms, one RK4 step per period), batch 1, 64, 1024, 8192, float32
    and float64. Large batches use short horizons (given per row): robot-steps
    per second is the figure. Trace+lower and XLA compile times are reported
    apart from the run time (median of ``--repeats`` warm runs, wall clock
    and process CPU time).
gradient
    ``jax.value_and_grad`` of the tuning loss (``tuning.trainer.make_loss``:
    scenario U, ``hclsmc_observer``, every gain tunable, mean risk) over its
    forward evaluation, horizons 1k / 4k / 16k control steps, ``SimConfig.remat``
    None / "step" / "segment". Peak memory two ways: XLA's compiled memory
    analysis (``temp_size_in_bytes``: the buffers live during the call, besides
    arguments and outputs) and the subprocess's peak RSS during the call
    (``VmHWM`` after resetting it through ``/proc/self/clear_refs``), minus the
    RSS before the call.
mujoco
    The MJCF model of :mod:`experiments.peers.mjcf` under the same open-loop leg
    forces: (a) validation — 0.5 s from the same state with the inputs that
    scenario U's closed loop applied (MuJoCo RK4, timestep 1e-4, stiff
    solref/solimp), trajectory difference of x = (z, α, β); (b) throughput —
    ``mujoco.rollout`` on all cores, timestep 1 ms RK4 (the step of our
    rollouts), beside our open-loop plant rollout (``vmap`` of a ``lax.scan`` of
    RK4 steps) at the same step, batch and precision (MuJoCo is float64).
pinocchio
    µs per ``pinocchio.constraintDynamics`` call (12-joint tree, three 3-D loop
    closures) beside ours (jitted single call, dispatch-bound; and per state
    of a vmapped batch), and the largest relative difference of ẍ over random
    states.
scipy
    Scenario U's closed loop in NumPy + ``solve_ivp`` (:mod:`experiments.peers.scipy_loop`)
    beside our batch-1 float64 rollout of the same horizon; time per rollout
    and trajectory difference.

Every comparison is a ratio measured in this run. The CPU may be shared with
other processes: the load average before and after is recorded next to the
numbers, and CPU-time throughputs (robot-steps per CPU-second) are given
beside wall-clock ones. Writes ``results/benchmark/metrics.json``,
``results/benchmark/table.md`` (also printed) and ``results/benchmark/ups_pu.xml``.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from typing import Any

import numpy as np

SECTIONS = ("throughput", "profile", "gradient", "mujoco", "pinocchio", "scipy")
RESULT_TAG = "BENCHMARK-RESULT "
DT = 1e-3  # control period of every scenario here [s]


# ==========================================================================
# Helpers shared by the workers.


def _median(x):
    return float(np.median(np.asarray(x, dtype=float)))


def _timed(fn, repeats: int, min_repeats: int = 3, budget_s: float = 20.0, warm_s: float | None = None) -> dict:
    """Median wall and process-CPU time of ``fn()`` (blocks) after one warm-up call.

    Repeats shrink to ``min_repeats`` when one call is long (so a section keeps
    to its budget). ``warm_s``: the caller already made the warm-up call, it took that long.
    """
    if warm_s is None:
        t0 = time.perf_counter()
        fn()
        warm = time.perf_counter() - t0
    else:
        warm = warm_s
    n = repeats if warm * repeats <= budget_s else max(min_repeats, int(budget_s / max(warm, 1e-9)))
    walls, cpus = [], []
    for _ in range(n):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return dict(wall_s=_median(walls), cpu_s=_median(cpus), repeats=n, walls=walls, warmup_s=warm)


def _compile(fn, *args) -> tuple[Any, dict]:
    """AOT-compile ``jax.jit(fn)`` for ``args``: (compiled, {trace_s, compile_s, memory})."""
    import jax

    t0 = time.perf_counter()
    lowered = jax.jit(fn).lower(*args)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    info = dict(trace_s=t1 - t0, compile_s=t2 - t1)
    try:
        ma = compiled.memory_analysis()
        info["memory"] = {k: int(getattr(ma, k)) for k in (
            "temp_size_in_bytes", "argument_size_in_bytes", "output_size_in_bytes",
            "alias_size_in_bytes", "generated_code_size_in_bytes")}
    except Exception as exc:  # not every backend implements it
        info["memory"] = {"error": f"{type(exc).__name__}: {exc}"}
    return compiled, info


def _rss_kib(field: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    return -1


def _peak_rss_of_call(fn) -> dict:
    """Peak RSS during ``fn()`` beyond the RSS before it (KiB), via VmHWM reset (Linux)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")  # resets the peak resident set size to the current one
    except OSError as exc:
        return {"error": f"cannot reset VmHWM: {exc}"}
    before = _rss_kib("VmRSS")
    fn()
    peak = _rss_kib("VmHWM")
    return dict(rss_before_kib=before, peak_kib=peak, delta_kib=peak - before)


def _log(msg: str) -> None:
    sys.stderr.write(f"  [{time.strftime('%H:%M:%S')}] {msg}\n")
    sys.stderr.flush()


def _partial(result: dict) -> None:
    """Emit a cumulative result now, so that a later hang or timeout loses only what follows."""
    sys.stdout.write(RESULT_TAG + json.dumps(dict(ok=True, partial=True, **result)) + "\n")
    sys.stdout.flush()


def _block(x):
    import jax

    return jax.block_until_ready(x)


# ==========================================================================
# Workers (run in subprocesses: ``--worker JSON``).


def _problem(robot: str, controller: str, n_steps: int, remat=None, sign_eps=None):
    from tuning import problem as P

    return P.named_problem(robot, controller, sign_eps=sign_eps,
                           scenario_kwargs=dict(horizon=n_steps * DT, remat=remat))


def worker_throughput(spec: dict) -> dict:
    import jax
    import jax.numpy as jnp

    from jaxrobot.scenarios import SamplerConfig
    from tuning import problem as P

    import threading

    rows = []
    for B, n in zip(spec["batches"], spec["steps"]):
        _log(f"throughput {spec['robot']}/{spec['controller']} {spec['dtype']} batch {B} x {n} steps")
        # jaxlib 0.10.2's batched LAPACK kernels (jnp.linalg.solve under vmap) fan out over
        # XLA's intra-op pool and block on it; two such calls running at once on a 2-thread
        # pool can deadlock. A row that hangs is reported (and retried once by the parent).
        started = time.perf_counter()
        done = threading.Event()

        def watch(B=B, n=n, started=started):
            # deadlocked = every thread asleep: the process's CPU time stops advancing
            last_cpu, last_t = time.process_time(), time.perf_counter()
            while not done.wait(2.0):
                now, cpu = time.perf_counter(), time.process_time()
                if cpu - last_cpu > 0.05:
                    last_cpu, last_t = cpu, now
                idle, total = now - last_t, now - started
                if idle > spec.get("idle_timeout_s", 20.0) or total > spec.get("row_timeout_s", 300.0):
                    why = f"no CPU time for {idle:.0f} s" if idle > 20 else f"over {total:.0f} s"
                    _log(f"  batch {B}: {why}: reporting a hang")
                    _partial(dict(rows=rows, hung=dict(batch=B, n_steps=n, after_s=total, why=why)))
                    os._exit(3)

        watchdog = threading.Thread(target=watch, daemon=True)
        watchdog.start()
        pr = _problem(spec["robot"], spec["controller"], n)
        batch = P.make_batch(pr, jax.random.PRNGKey(B), B, SamplerConfig())

        def run(gains, batch):
            tr = P.rollout_batch(pr, gains, batch)
            return tr.final_state, jnp.mean(tr.error ** 2, axis=(1, 2)), tr.diverged

        compiled, info = _compile(run, pr.base_gains, batch)
        t = _timed(lambda: _block(compiled(pr.base_gains, batch)), spec["repeats"], budget_s=spec["budget_s"])
        _, mse, div = compiled(pr.base_gains, batch)
        rows.append(dict(batch=B, n_steps=n, horizon_s=n * DT, **info, **t,
                         steps_per_s=B * n / t["wall_s"], steps_per_cpu_s=B * n / max(t["cpu_s"], 1e-12),
                         diverged_fraction=float(jnp.mean(div)), mean_sq_error=float(jnp.mean(mse))))
        _log(f"  compile {info['trace_s'] + info['compile_s']:.1f} s, {rows[-1]['steps_per_s']:.3g} steps/s")
        done.set()
        _partial(dict(rows=rows, backend=jax.default_backend(), devices=len(jax.devices())))
    return dict(rows=rows, backend=jax.default_backend(), devices=len(jax.devices()))


def worker_gradient(spec: dict) -> dict:
    import jax

    from jaxrobot.scenarios import SamplerConfig
    from tuning import objective, trainer, transforms
    from tuning import problem as P

    N, remat, B = spec["n_steps"], spec["remat"], spec["batch"]
    _log(f"gradient: horizon {N} steps, remat={remat}, batch {B}, {spec['dtype']}")
    pr = _problem("ups_pu", "hclsmc_observer", N, remat=remat, sign_eps=0.01)
    batch = P.make_batch(pr, jax.random.PRNGKey(0), B, SamplerConfig())
    theta = transforms.init_params(pr.base_gains, list(pr.base_gains._fields), pr.constraints)
    norms = {k: 1.0 for k in objective.TERMS}
    loss = trainer.make_loss(pr, objective.LossWeights(), trainer.TrainConfig())

    def f(th):
        return loss(th, batch, norms)[0]

    out = dict(n_steps=N, remat=remat, batch=B, xla_flags=spec.get("xla_flags", ""))
    for name, fn in (("forward", f), ("grad", jax.value_and_grad(f))):
        compiled, info = _compile(fn, theta)
        _log(f"  {name}: compiled in {info['trace_s'] + info['compile_s']:.1f} s")
        box = {}
        t0 = time.perf_counter()
        rss = _peak_rss_of_call(lambda: box.setdefault("v", _block(compiled(theta))))  # also the warm-up
        reps = spec["repeats"] * (3 if name == "forward" else 1)  # the forward is cheap: more repeats, less noise
        t = _timed(lambda: _block(compiled(theta)), reps, min_repeats=1, budget_s=spec["budget_s"],
                   warm_s=time.perf_counter() - t0)
        _log(f"  {name}: {t['wall_s']:.3g} s per call")
        value = box["v"]
        finite = bool(np.all([np.all(np.isfinite(np.asarray(v))) for v in jax.tree_util.tree_leaves(value)]))
        out[name] = dict(**info, **t, rss=rss, finite=finite, hlo=_hlo_counts(compiled))
    out["ratio"] = out["grad"]["wall_s"] / out["forward"]["wall_s"]
    return out


def _closed_loop_inputs(horizon: float):
    """u_k (N, 3) of scenario U's closed loop (hclsmc_observer) and its disturbance signal."""
    import jax

    from jaxrobot import robots
    from jaxrobot import scenarios as sc
    from jaxrobot.control import registry

    scen = robots.get("ups_pu").scenario(horizon=horizon)
    tr = jax.jit(lambda g: sc.run(scen, registry.make("hclsmc_observer"), g))(
        robots.get("ups_pu").default_gains("hclsmc_observer"))
    return scen, np.asarray(tr.u)


def _open_loop_fn(params, h: float):
    """jit(vmap(x0 ↦ RK4 trajectory under held inputs (N, 6) = (τ, d))) of our plant."""
    import jax

    from jaxrobot.robots import ups_pu
    from jaxrobot.sim import rk4_step

    def one(s0, ctrl):
        def step(s, c):
            s = rk4_step(lambda t, x: ups_pu.dynamics(params, x, c[:3], c[3:]), s, 0.0, h)
            return s, s

        return jax.lax.scan(step, s0, ctrl)

    return one


def worker_mujoco(spec: dict) -> dict:
    import jax
    import jax.numpy as jnp
    import mujoco
    from mujoco import rollout

    from experiments.peers import mjcf
    from jaxrobot.robots import ups_pu

    out = dict(version=mujoco.__version__, engine=mujoco.mj_versionString(), nthread=os.cpu_count())
    params = ups_pu.default_params(5.0)  # scenario U's true plant (viscous leg friction 5 N s/m)
    spec_state = mujoco.mjtState.mjSTATE_FULLPHYSICS

    # (a) validation over 0.5 s with the closed loop's inputs, at two step sizes
    val = []
    T = spec["validation_horizon"]
    scen, u_cl = _closed_loop_inputs(T)
    x0, xd0 = np.asarray(scen.state0[:3]), np.asarray(scen.state0[3:])
    for h in spec["validation_steps"]:
        _log(f"mujoco validation: {T} s at timestep {h}")
        n = int(round(T / h))
        t = np.arange(n) * h
        u = u_cl[np.minimum((t / DT + 1e-9).astype(int), len(u_cl) - 1)]
        d = np.asarray(jax.vmap(scen.disturbance)(jnp.asarray(t)))
        ctrl = np.concatenate([u, d], 1)
        m = mjcf.load_model(params, timestep=h)
        s0 = mjcf.full_state(m, params, x0, xd0)
        st, _ = rollout.rollout(m, mujoco.MjData(m), s0[None], ctrl[None])
        qs, _ = mjcf.state_slices(m)
        x_mj = st[0][:, qs][:, :3]
        _, traj = jax.jit(_open_loop_fn(params, h))(jnp.asarray(scen.state0), jnp.asarray(ctrl))
        x_ours = np.asarray(traj)[:, :3]
        data = mujoco.MjData(m)
        mujoco.mj_setState(m, data, st[0][-1], spec_state)
        mujoco.mj_forward(m, data)
        diff = np.abs(x_mj - x_ours)
        val.append(dict(timestep=h, integrator="RK4", solref=[2 * h, 1.0], solimp=[0.9999, 0.9999, 0.001],
                        horizon_s=T, max_abs_diff=diff.max(0).tolist(),
                        max_rel_diff=float(diff.max() / np.abs(x_ours - x_ours[0]).max()),
                        range=np.ptp(x_ours, 0).tolist(),
                        final_loop_violation_m=float(np.max(np.abs(data.efc_pos)))))
        _log(f"  max |Δx| = {diff.max(0)}")
    out["validation"] = val

    # (b) throughput at the step of our rollouts (1 ms, RK4), open loop, from rest at the sanity pose
    h = DT
    m = mjcf.load_model(params, timestep=h)
    x_s = np.array([0.5, 0.05, -0.03])
    tau_s = np.asarray(ups_pu.static_leg_forces(params, jnp.asarray(x_s)))
    s0 = mjcf.full_state(m, params, x_s, np.zeros(3))
    rows = []
    with rollout.Rollout(nthread=os.cpu_count()) as ro:
        for B, n in zip(spec["batches"], spec["steps"]):
            _log(f"mujoco rollout: batch {B} x {n} steps")
            ctrl = np.tile(np.concatenate([tau_s, np.zeros(3)]), (1, n, 1))
            init = np.tile(s0, (B, 1))
            data = [mujoco.MjData(m) for _ in range(os.cpu_count())]
            t = _timed(lambda: ro.rollout(m, data, init, ctrl), spec["repeats"], budget_s=spec["budget_s"])
            rows.append(dict(batch=B, n_steps=n, **t, steps_per_s=B * n / t["wall_s"],
                             steps_per_cpu_s=B * n / max(t["cpu_s"], 1e-12)))
            _log(f"  {rows[-1]['steps_per_s']:.3g} steps/s")
    out["rollout"] = rows

    # ours: the same open-loop rollouts (float64 here; float32 in a second worker)
    out["ours_open_loop"] = _ours_open_loop(spec, params, tau_s, x_s)
    return out


def _ours_open_loop(spec, params, tau_s, x_s) -> list:
    import jax
    import jax.numpy as jnp

    rows = []
    for B, n in zip(spec["batches"], spec["steps"]):
        one = _open_loop_fn(params, DT)
        fn = jax.vmap(lambda s0, c: one(s0, c)[0], in_axes=(0, None))
        s0 = jnp.tile(jnp.concatenate([jnp.asarray(x_s), jnp.zeros(3)]), (B, 1))
        ctrl = jnp.tile(jnp.concatenate([jnp.asarray(tau_s), jnp.zeros(3)]), (n, 1))
        compiled, info = _compile(fn, s0, ctrl)
        t = _timed(lambda: _block(compiled(s0, ctrl)), spec["repeats"], budget_s=spec["budget_s"])
        rows.append(dict(batch=B, n_steps=n, dtype=str(s0.dtype), **info, **t, steps_per_s=B * n / t["wall_s"],
                         steps_per_cpu_s=B * n / max(t["cpu_s"], 1e-12)))
        _log(f"ours open loop {s0.dtype} batch {B}: {rows[-1]['steps_per_s']:.3g} steps/s")
    return rows


def worker_open_loop(spec: dict) -> dict:
    import jax.numpy as jnp

    from jaxrobot.robots import ups_pu

    params = ups_pu.default_params(5.0)
    x_s = np.array([0.5, 0.05, -0.03])
    tau_s = np.asarray(ups_pu.static_leg_forces(params, jnp.asarray(x_s)))
    return dict(ours_open_loop=_ours_open_loop(spec, params, tau_s, x_s))


def worker_pinocchio(spec: dict) -> dict:
    import jax
    import jax.numpy as jnp
    import pinocchio as pin

    from experiments.peers import geometry as geo
    from experiments.peers import pinocchio_model as pm
    from jaxrobot.robots import ups_pu

    params = ups_pu.default_params(5.0)
    robot = pm.build(params)
    n = spec["n_states"]
    rng = np.random.default_rng(1)
    x, xd = geo.sample_states(0, n)
    tau = rng.uniform(10.0, 35.0, (n, 3))
    d = rng.normal(0.0, 1.0, (n, 3)) * np.array([2.0, 0.1, 0.1])
    qv = [geo.joint_state(robot.numbers, x[i], xd[i]) for i in range(n)]
    torques = [pm.joint_torques(robot, v, tau[i], d[i]) for i, (q, v) in enumerate(qv)]
    _log(f"pinocchio: {n} states")

    acc = np.empty((n, 3))

    def pin_all():
        for i, (q, v) in enumerate(qv):
            acc[i] = pin.constraintDynamics(robot.model, robot.data, q, v, torques[i], robot.constraints,
                                            robot.constraint_data, robot.settings)[robot.central_v]

    t_pin = _timed(pin_all, spec["repeats"], budget_s=spec["budget_s"])
    fd = lambda a, b, c, e: ups_pu.forward_dynamics(params, a, b, c, e)
    X, XD, TAU, D = (jnp.asarray(a) for a in (x, xd, tau, d))
    batched, info_b = _compile(jax.vmap(fd), X, XD, TAU, D)
    t_batch = _timed(lambda: _block(batched(X, XD, TAU, D)), spec["repeats"], budget_s=spec["budget_s"])
    single, info_s = _compile(fd, X[0], XD[0], TAU[0], D[0])
    m = min(n, 500)
    per_state = [tuple(jax.device_put(np.asarray(a[i])) for a in (x, xd, tau, d)) for i in range(m)]

    def ours_single():  # one jitted call per state, as a user stepping a simulator would
        for args in per_state:
            _block(single(*args))

    t_single = _timed(ours_single, spec["repeats"], budget_s=spec["budget_s"])
    ours = np.asarray(batched(X, XD, TAU, D))
    rel = np.max(np.abs(acc - ours), 1) / np.maximum(np.max(np.abs(ours), 1), 1e-12)
    return dict(version=pin.__version__, n_states=n,
                pinocchio_us_per_call=t_pin["wall_s"] / n * 1e6,
                ours_jit_single_us_per_call=t_single["wall_s"] / m * 1e6,
                ours_vmap_us_per_state=t_batch["wall_s"] / n * 1e6,
                ours_compile_s=info_b["trace_s"] + info_b["compile_s"],
                max_rel_diff=float(rel.max()), median_rel_diff=float(np.median(rel)),
                timings=dict(pinocchio=t_pin, ours_batch=t_batch, ours_single=t_single))


def worker_scipy(spec: dict) -> dict:
    import jax
    import scipy

    from experiments.peers import scipy_loop
    from jaxrobot import robots
    from jaxrobot import scenarios as sc
    from jaxrobot.control import registry

    H = spec["horizon"]
    gains = robots.get("ups_pu").default_gains("hclsmc_observer")
    _log(f"scipy: scenario U closed loop, {H} s, solve_ivp per control period")
    res = {}

    def run_scipy():
        res["r"] = scipy_loop.rollout(gains, horizon=H)

    t_sp = _timed(run_scipy, spec["repeats"], min_repeats=1, budget_s=spec["budget_s"])
    scen = robots.get("ups_pu").scenario(horizon=H)
    ctrl = registry.make("hclsmc_observer")
    compiled, info = _compile(lambda g: sc.run(scen, ctrl, g), gains)
    t_ours = _timed(lambda: _block(compiled(gains)), spec["repeats"], budget_s=spec["budget_s"])
    tr = compiled(gains)
    diff = np.abs(np.asarray(tr.y) - res["r"]["x"])
    return dict(scipy_version=scipy.__version__, horizon_s=H, scipy=t_sp, ours=t_ours, ours_compile=info,
                scipy_nfev_per_period=res["r"]["nfev"] / int(round(H / DT)),
                max_abs_diff=diff.max(0).tolist(), ratio=t_sp["wall_s"] / t_ours["wall_s"])


def _hlo_counts(compiled) -> dict:
    """Op counts of an optimized HLO module: kernels (fusions and other thunks) in the
    entry computation and in the body of the largest while loop (one scan step)."""
    import collections
    import re

    txt = compiled.as_text()
    comps, name, buf, entry = {}, None, [], None
    for line in txt.splitlines():
        head = re.match(r"^(?:ENTRY )?%?([\w\.\-]+) .*\{$", line)
        if head and not line.startswith(" "):
            name, buf = head.group(1), []
            entry = name if line.startswith("ENTRY") else entry
        elif line.startswith("}") and name is not None:
            comps[name], name = buf, None
        elif name is not None:
            buf.append(line)

    def count(lines):
        ops = collections.Counter(re.findall(r"=\s*\S+\s+([a-z\-]+)\(", "\n".join(lines)))
        for trivial in ("parameter", "constant", "get-tuple-element", "tuple", "bitcast"):
            ops.pop(trivial, None)
        return ops

    bodies = re.findall(r"while\(.*?body=%?([\w\.\-]+)", txt)
    body = max(bodies, key=lambda b: len(comps.get(b, [])), default=None)
    body_ops = count(comps.get(body, []))
    fused = [c for c in comps if c.startswith("fused") or "fusion" in c]
    entry_ops = count(comps.get(entry, []))
    return dict(entry_kernels=int(sum(entry_ops.values())), entry_ops=dict(entry_ops.most_common(8)),
                body_kernels=int(sum(body_ops.values())), body_ops=dict(body_ops.most_common(8)),
                fusion_computations=len(fused), hlo_lines=txt.count("\n"))


def worker_profile(spec: dict) -> dict:
    """Where one closed-loop step of scenario U goes, at batch B: the plant's
    state derivative (×4 per RK4 step), the nominal control model, the
    controller step, and the whole scan step; plus HLO kernel counts."""
    import jax
    import jax.numpy as jnp

    from jaxrobot.control.base import Observation
    from jaxrobot.robots import ups_pu
    from jaxrobot.scenarios import SamplerConfig
    from jaxrobot.sim import rk4_step
    from tuning import problem as P

    B, n = spec["batch"], spec["n_steps"]
    pr = _problem("ups_pu", "hclsmc_observer", n)
    s = pr.scenario
    batch = P.make_batch(pr, jax.random.PRNGKey(0), B, SamplerConfig())
    gains = pr.base_gains
    pp, S = batch.plant_params, batch.state0
    U = jnp.broadcast_to(jnp.asarray(ups_pu.static_leg_forces(s.plant_params, s.state0[:3])), (B, 3))
    Dd = jnp.zeros((B, 3))
    model_fn = lambda y, yd: s.plant.control_model(s.model_params, y, yd)

    def obs_of(state):
        return Observation(t=jnp.zeros(()), y=state[:3], yd=state[3:], ref=s.reference(jnp.zeros(())))

    cstate = jax.vmap(lambda st: pr.controller.init(gains, obs_of(st), model_fn))(S)
    parts = dict(
        dynamics=(jax.vmap(lambda p, x, u, d: s.plant.dynamics(p, x, u, d)), (pp, S, U, Dd)),
        rk4_step=(jax.vmap(lambda p, x, u, d: rk4_step(lambda t, z: s.plant.dynamics(p, z, u, d), x, 0.0, DT)),
                  (pp, S, U, Dd)),
        control_model=(jax.vmap(model_fn), (S[:, :3], S[:, 3:])),
        controller_step=(jax.vmap(lambda c, x: pr.controller.step(gains, c, obs_of(x), model_fn, DT)[0]),
                         (cstate, S)),
    )
    out = dict(batch=B, n_steps=n, parts={})
    for name, (fn, args) in parts.items():
        compiled, info = _compile(fn, *args)
        t = _timed(lambda: _block(compiled(*args)), spec["repeats"] * 4, budget_s=spec["budget_s"] / 4)
        out["parts"][name] = dict(us_per_call=t["wall_s"] * 1e6, us_per_robot=t["wall_s"] * 1e6 / B,
                                  compile_s=info["trace_s"] + info["compile_s"])
    compiled, info = _compile(lambda g, b: P.rollout_batch(pr, g, b).final_state, gains, batch)
    t = _timed(lambda: _block(compiled(gains, batch)), spec["repeats"], budget_s=spec["budget_s"])
    out["closed_loop_step"] = dict(us_per_step=t["wall_s"] * 1e6 / n, us_per_robot_step=t["wall_s"] * 1e6 / (n * B),
                                   compile_s=info["trace_s"] + info["compile_s"])
    out["hlo"] = _hlo_counts(compiled)
    single, _ = _compile(lambda x: ups_pu.forward_dynamics(s.plant_params, x[:3], x[3:], x[:3], x[3:]), s.state0)
    out["hlo_forward_dynamics"] = _hlo_counts(single)
    return out


WORKERS = dict(throughput=worker_throughput, gradient=worker_gradient, mujoco=worker_mujoco,
               open_loop=worker_open_loop, pinocchio=worker_pinocchio, scipy=worker_scipy,
               profile=worker_profile)


def run_worker(spec: dict) -> None:
    import jax

    jax.config.update("jax_enable_x64", spec.get("dtype", "float64") == "float64")
    try:
        result = dict(ok=True, **WORKERS[spec["task"]](spec))
    except ImportError as exc:
        result = dict(ok=False, skipped=f"{type(exc).__name__}: {exc}")
    except Exception as exc:  # reported in the table, the other sections go on
        import traceback

        traceback.print_exc()
        result = dict(ok=False, error=f"{type(exc).__name__}: {exc}")
    sys.stdout.write(RESULT_TAG + json.dumps(result) + "\n")
    sys.stdout.flush()


# ==========================================================================
# The orchestrating process.


def spawn(spec: dict, timeout: float) -> dict:
    """Run one worker in a subprocess; its result dict (or an error/timeout record)."""
    env = dict(os.environ)
    env["JAX_ENABLE_X64"] = "1" if spec.get("dtype", "float64") == "float64" else "0"
    if spec.get("xla_flags"):
        env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + spec["xla_flags"]).strip()
    # our arrays are tiny: BLAS threads only compete with XLA's (and OpenBLAS's pool inside
    # XLA's LAPACK custom calls is a deadlock risk), so every worker runs single-threaded BLAS
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    cmd = [sys.executable, "-m", "experiments.benchmark", "--worker", json.dumps(spec)]
    t0 = time.perf_counter()
    note = None
    try:
        proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=None, text=True, timeout=timeout, env=env,
                              cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        stdout, code = proc.stdout, proc.returncode
    except subprocess.TimeoutExpired as exc:
        stdout = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        code, note = None, f"timed out after {timeout:.0f} s"
    for line in stdout.splitlines()[::-1]:
        if line.startswith(RESULT_TAG):
            res = json.loads(line[len(RESULT_TAG):])
            res["spec"], res["process_s"] = spec, time.perf_counter() - t0
            if note or res.get("partial"):
                res["incomplete"] = note or f"worker exited with {code} after a partial result"
            return res
    return dict(ok=False, error=note or f"worker exited with {code} without a result", spec=spec)


def spawn_throughput(spec: dict, timeout: float) -> dict:
    """A throughput worker; a batch size that hangs is retried once in a fresh process,
    then recorded under ``hung`` and the remaining batch sizes go on."""
    rows, hung, todo, retried = [], [], list(zip(spec["batches"], spec["steps"])), set()
    last = None
    while todo:
        sub = dict(spec, batches=[b for b, _ in todo], steps=[n for _, n in todo])
        last = spawn(sub, timeout)
        rows += last.get("rows", []) if last.get("ok") else []
        done = {r["batch"] for r in rows}
        h = last.get("hung")
        if not last.get("ok") and not h:
            break
        before = len(todo)
        todo = [(b, n) for b, n in todo if b not in done]
        if not h and len(todo) == before:
            break  # neither progress nor a reported hang: give up on the rest
        if h:
            print(f"    -> batch {h['batch']} hung ({h.get('why', '')}, after {h['after_s']:.0f} s)"
                  + (" again: giving up on it" if h["batch"] in retried else ": retrying once"), flush=True)
            if h["batch"] in retried:
                hung.append(h)
                todo = [(b, n) for b, n in todo if b != h["batch"]]
            retried.add(h["batch"])
        elif not last.get("partial"):
            break
    if not rows and last is not None and not last.get("ok"):
        return last
    return dict(ok=True, rows=rows, hung=hung, spec=spec)


def machine_info() -> dict:
    import importlib.metadata as md

    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    versions = {}
    for pkg in ("jax", "jaxlib", "numpy", "scipy", "optax", "mujoco", "mujoco-core", "pin"):
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None
    return dict(cpu=cpu, cores=os.cpu_count(), python=platform.python_version(), platform=platform.platform(),
                versions=versions)


def _ints(s: str) -> list:
    return [int(v) for v in s.split(",") if v]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m experiments.benchmark", description=__doc__.split("\n")[0])
    p.add_argument("--sections", default=",".join(SECTIONS), help=f"comma list of {SECTIONS}")
    p.add_argument("--batches", default="1,64,1024,8192")
    p.add_argument("--steps", default="1000,250,50,20", help="control steps (1 ms) per batch size")
    p.add_argument("--dtypes", default="float32,float64")
    p.add_argument("--repeats", type=int, default=5, help="timed warm runs per figure (median)")
    p.add_argument("--budget", type=float, default=15.0, help="seconds of timed runs per figure (fewer repeats if longer)")
    p.add_argument("--grad-horizons", default="1000,4000,16000", help="control steps")
    p.add_argument("--grad-remat", default="none,step,segment")
    p.add_argument("--grad-batch", type=int, default=8, help="rollouts in the loss (the tuning CLI's default)")
    p.add_argument("--grad-dtype", default="float32")
    p.add_argument("--grad-xla-flags", default="--xla_cpu_use_fusion_emitters=false",
                   help="XLA_FLAGS of the gradient workers (with XLA's defaults the backward pass of the "
                        "closed loop takes ~5x longer to compile; pass '' to measure that)")
    p.add_argument("--xla-flags", default="", help="XLA_FLAGS of every other worker (default: XLA's defaults)")
    p.add_argument("--mujoco-batches", default="1,64,1024")
    p.add_argument("--mujoco-steps", default="1000,250,50")
    p.add_argument("--pinocchio-states", type=int, default=2000)
    p.add_argument("--scipy-horizon", type=float, default=0.5, help="simulated seconds per SciPy rollout")
    p.add_argument("--timeout", type=float, default=480.0, help="seconds per worker process")
    p.add_argument("--row-timeout", type=float, default=150.0,
                   help="seconds without progress after which a throughput row counts as hung")
    p.add_argument("--quick", action="store_true", help="small sizes everywhere (smoke test)")
    p.add_argument("--out", default=os.path.join("results", "benchmark"))
    p.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    return p


def plan(args) -> list:
    """Worker specs in run order."""
    if args.quick:
        args.batches, args.steps, args.repeats = "1,64", "100,20", 2
        args.grad_horizons, args.grad_remat = "100", "none,step"
        args.mujoco_batches, args.mujoco_steps, args.pinocchio_states, args.scipy_horizon = "1,64", "100,20", 100, 0.05
    sections = [s for s in args.sections.split(",") if s]
    for s in sections:
        if s not in SECTIONS:
            raise SystemExit(f"unknown section {s!r}; choose from {SECTIONS}")
    common = dict(repeats=args.repeats, budget_s=args.budget, xla_flags=args.xla_flags)
    specs = []
    if "throughput" in sections:
        for robot, ctrl in (("ups_pu", "hclsmc_observer"), ("rrc", "nn_tsmc")):
            for dt in args.dtypes.split(","):
                specs.append(dict(task="throughput", robot=robot, controller=ctrl, dtype=dt, row_timeout_s=args.row_timeout,
                                  batches=_ints(args.batches), steps=_ints(args.steps), **common))
    if "profile" in sections:
        specs.append(dict(task="profile", dtype="float32", batch=64 if args.quick else 1024,
                          n_steps=20 if args.quick else 100, **common))
    if "mujoco" in sections:
        mj = dict(batches=_ints(args.mujoco_batches), steps=_ints(args.mujoco_steps),
                  validation_horizon=0.05 if args.quick else 0.5, validation_steps=[1e-4, 1e-3], **common)
        specs.append(dict(task="mujoco", dtype="float64", **mj))
        specs.append(dict(task="open_loop", dtype="float32", **mj))
    if "pinocchio" in sections:
        specs.append(dict(task="pinocchio", dtype="float64", n_states=args.pinocchio_states, **common))
    if "scipy" in sections:
        specs.append(dict(task="scipy", dtype="float64", horizon=args.scipy_horizon, xla_flags=args.xla_flags,
                          repeats=min(args.repeats, 3), budget_s=args.budget))
    if "gradient" in sections:
        for N in _ints(args.grad_horizons):
            for remat in args.grad_remat.split(","):
                specs.append(dict(task="gradient", dtype=args.grad_dtype, n_steps=N,
                                  remat=None if remat == "none" else remat, batch=args.grad_batch,
                                  xla_flags=args.grad_xla_flags,
                                  repeats=min(args.repeats, 3), budget_s=args.budget))
    return specs


def main(argv=None) -> dict:
    args = build_parser().parse_args(argv)
    if args.worker is not None:
        run_worker(json.loads(args.worker))
        return {}
    specs = plan(args)
    os.makedirs(args.out, exist_ok=True)
    t_start = time.perf_counter()
    meta = dict(machine=machine_info(), load_before=os.getloadavg(), started=time.strftime("%Y-%m-%d %H:%M:%S"),
                args=vars(args))
    print(f"benchmark: {len(specs)} worker processes on {meta['machine']['cpu']} ({meta['machine']['cores']} cores), "
          f"load average {meta['load_before'][0]:.1f}", flush=True)
    results = []
    for i, spec in enumerate(specs):
        label = ", ".join(f"{k}={v}" for k, v in spec.items() if k not in ("repeats", "budget_s", "xla_flags"))
        print(f"[{i + 1}/{len(specs)}] {label}", flush=True)
        r = spawn_throughput(spec, args.timeout) if spec["task"] == "throughput" else spawn(spec, args.timeout)
        results.append(r)
        if not r.get("ok"):
            print(f"    -> {r.get('skipped') or r.get('error')}", flush=True)
    meta["load_after"] = os.getloadavg()
    meta["total_s"] = time.perf_counter() - t_start
    metrics = summarize(results, meta)
    try:
        from experiments.peers import mjcf

        mjcf.write_xml(os.path.join(args.out, "ups_pu.xml"))
    except Exception as exc:  # only a copy for the reader
        print(f"(could not write the MJCF copy: {exc})")
    table = render_table(metrics)
    with open(os.path.join(args.out, "metrics.json"), "w") as f:
        json.dump(metrics, f, indent=1, default=float)
    with open(os.path.join(args.out, "table.md"), "w") as f:
        f.write(table)
    print(table)
    print(f"wrote {os.path.join(args.out, 'metrics.json')} and {os.path.join(args.out, 'table.md')} "
          f"({meta['total_s']:.0f} s)")
    return metrics


# ==========================================================================
# Summary and table.


def summarize(results: list, meta: dict) -> dict:
    """Group raw worker results and compute the ratios to the peers."""
    m = dict(meta=meta, throughput=[], gradient=[], mujoco=None, open_loop_float32=None, pinocchio=None,
             scipy=None, profile=None, failures=[])
    for r in results:
        spec = r.get("spec", {})
        if not r.get("ok"):
            m["failures"].append(dict(task=spec.get("task"), spec=spec, reason=r.get("skipped") or r.get("error")))
            continue
        task = spec["task"]
        if r.get("incomplete"):
            m["failures"].append(dict(task=task, spec=spec, reason="incomplete: " + r["incomplete"]))
        if task == "throughput":
            for h in r.get("hung", []):
                m["failures"].append(dict(task=task, spec=dict(spec, batch=h["batch"]),
                                          reason=f"batch {h['batch']} hung twice ({h.get('why', '')}): "
                                                 "batched-LAPACK thread-pool deadlock of jaxlib 0.10"))
            for row in r["rows"]:
                m["throughput"].append(dict(robot=spec["robot"], controller=spec["controller"],
                                            dtype=spec["dtype"], **row))
        elif task == "gradient":
            m["gradient"].append({k: v for k, v in r.items() if k not in ("spec", "ok")})
        elif task == "mujoco":
            m["mujoco"] = {k: v for k, v in r.items() if k not in ("spec", "ok")}
        elif task == "open_loop":
            m["open_loop_float32"] = r["ours_open_loop"]
        elif task in ("pinocchio", "scipy", "profile"):
            m[task] = {k: v for k, v in r.items() if k not in ("spec", "ok")}
    # ratios to MuJoCo at the same batch size (our closed loop and our open loop vs its open loop)
    mj = {row["batch"]: row["steps_per_s"] for row in (m["mujoco"] or {}).get("rollout", [])}
    for row in m["throughput"]:
        if row["batch"] in mj:
            row["vs_mujoco"] = row["steps_per_s"] / mj[row["batch"]]
    for rows in ((m["mujoco"] or {}).get("ours_open_loop", []), m["open_loop_float32"] or []):
        for row in rows:
            if row["batch"] in mj:
                row["vs_mujoco"] = row["steps_per_s"] / mj[row["batch"]]
    m["targets"] = targets(m)
    return m


def _find(rows, **kw):
    for r in rows:
        if all(r.get(k) == v for k, v in kw.items()):
            return r
    return None


def targets(m: dict) -> list:
    """The issue's targets with the measured value and whether they were met."""
    out = []
    u1024 = _find(m["throughput"], robot="ups_pu", batch=1024, dtype="float32")
    if u1024:
        out.append(dict(target="scenario U closed loop ≥ 2e6 robot-steps/s at batch 1024 (float32)",
                        measured=u1024["steps_per_s"], met=u1024["steps_per_s"] >= 2e6,
                        factor=u1024["steps_per_s"] / 2e6))
        if "vs_mujoco" in u1024:
            out.append(dict(target="… and ≥ 25× MuJoCo on the same cores", measured=u1024["vs_mujoco"],
                            met=u1024["vs_mujoco"] >= 25, factor=u1024["vs_mujoco"] / 25))
    comp = [r["trace_s"] + r["compile_s"] for r in m["throughput"]]
    if comp:
        out.append(dict(target="compile of a closed-loop rollout ≤ 10 s (max over rows)", measured=max(comp),
                        met=max(comp) <= 10, factor=max(comp) / 10))
    ratios = [g["ratio"] for g in m["gradient"]]
    if ratios:
        best = min(ratios)
        out.append(dict(target="gradient of the tuning loss ≤ 3× the forward (best config)", measured=best,
                        met=best <= 3, factor=best / 3))
        out.append(dict(target="gradient ≤ 4× the forward in every config (worst)", measured=max(ratios),
                        met=max(ratios) <= 4, factor=max(ratios) / 4))
    for remat in ("step", "segment"):
        g = sorted((g for g in m["gradient"] if g["remat"] == remat), key=lambda g: g["n_steps"])
        if len(g) >= 2:
            tm = [x["grad"]["memory"].get("temp_size_in_bytes", np.nan) for x in g]
            growth = tm[-1] / tm[0]
            horizon = g[-1]["n_steps"] / g[0]["n_steps"]
            # sub-linear: well below proportional; √-growth is what nested checkpointing promises
            bound = 2.0 * np.sqrt(horizon)
            out.append(dict(target=f"remat={remat}: grad memory sub-linear in the horizon (XLA temp grows ≤ "
                                   f"2·√{_fmt(horizon)} = {_fmt(bound)}× for {_fmt(horizon)}× the steps)",
                            measured=growth, met=growth <= bound, factor=growth / bound))
    big = [g for g in m["gradient"] if g["n_steps"] >= 16000 and g["remat"] is not None]
    if big:
        mem = min(g["grad"]["memory"].get("temp_size_in_bytes", np.inf) for g in big)
        out.append(dict(target="16k-step gradient within 1 GiB with remat (XLA temp)", measured=mem / 2**30,
                        met=mem <= 2**30, factor=mem / 2**30))
    return out


def _fmt(x, digits=3):
    if x is None:
        return "–"
    if isinstance(x, str):
        return x
    x = float(x)
    if not np.isfinite(x):
        return str(x)
    if x != 0 and (abs(x) >= 1e5 or abs(x) < 1e-3):
        return f"{x:.{digits - 1}e}"
    return f"{x:.{digits}g}"


def render_table(m: dict) -> str:
    meta = m["meta"]
    mach = meta["machine"]
    v = mach["versions"]
    L = ["# jaxrobot benchmark", "",
         f"Machine: {mach['cpu']}, {mach['cores']} cores, Python {mach['python']}; "
         + ", ".join(f"{k} {v[k]}" for k in v if v[k]) + ".",
         f"Load average (1 min) {meta['load_before'][0]:.1f} before, {meta['load_after'][0]:.1f} after "
         f"(the CPU is shared with other processes: wall-clock figures are pessimistic, compare ratios "
         f"measured in this run and the CPU-time columns). Total {meta['total_s']:.0f} s. Medians of up to "
         f"{meta['args']['repeats']} warm runs.", ""]
    if m["throughput"]:
        L += ["## Closed-loop rollout throughput", "",
              "Control period 1 ms, one RK4 step per period, a perturbed batch (vmap). Compile = trace+lower "
              "+ XLA compile. × MuJoCo: our closed loop over MuJoCo's open-loop rollout (same batch, 1 ms RK4, "
              "all cores).", "",
              "| scenario | controller | dtype | batch | steps (horizon) | compile [s] | robot-steps/s | "
              "steps/CPU-s | × MuJoCo | diverged |",
              "|---|---|---|---:|---:|---:|---:|---:|---:|---:|"]
        hung = [f for f in m["failures"] if "hung" in f["reason"]]
        if hung:
            L[-4] += (" Rows missing below hung (every thread asleep) twice: on this jaxlib, batched LAPACK "
                      "calls (`jnp.linalg.solve`, `cholesky`, ... under vmap) fan out over XLA's intra-op pool "
                      "and block on it, and two such kernels running at once exhaust a 2-thread pool.")
        for r in m["throughput"]:
            scen = "U (3UPS/PU)" if r["robot"] == "ups_pu" else "R (3-RRC)"
            L.append(f"| {scen} | {r['controller']} | {r['dtype']} | {r['batch']} | {r['n_steps']} "
                     f"({r['horizon_s']:g} s) | {_fmt(r['trace_s'] + r['compile_s'])} | {_fmt(r['steps_per_s'])} | "
                     f"{_fmt(r['steps_per_cpu_s'])} | {_fmt(r.get('vs_mujoco'))} | {_fmt(r['diverged_fraction'])} |")
        L.append("")
    pf = m["profile"]
    if pf:
        L += [f"## Where a closed-loop step goes (scenario U, hclsmc_observer, float32, batch {pf['batch']})", "",
              "Each part compiled and timed alone under vmap (µs per robot). A closed-loop step is one controller "
              "step (nominal model + observer + law) and one RK4 step (4 plant derivatives).", "",
              "| part | µs per robot | compile [s] |", "|---|---:|---:|"]
        for name, r in pf["parts"].items():
            L.append(f"| {name} | {_fmt(r['us_per_robot'])} | {_fmt(r['compile_s'])} |")
        c = pf["closed_loop_step"]
        h, hf = pf["hlo"], pf["hlo_forward_dynamics"]
        L += [f"| whole closed-loop step (scan) | {_fmt(c['us_per_robot_step'])} | {_fmt(c['compile_s'])} |", "",
              f"Optimized HLO: one scan step of the rollout runs {h['body_kernels']} kernels/thunks "
              f"({', '.join(f'{k} {v}' for k, v in h['body_ops'].items())}); one `forward_dynamics` call compiles to "
              f"{hf['entry_kernels']} ({', '.join(f'{k} {v}' for k, v in hf['entry_ops'].items())}). "
              f"One scan step of the whole batch takes {_fmt(c['us_per_step'])} µs.", ""]
    if m["gradient"]:
        L += ["## Gradient cost of the tuning loss", "",
              "value_and_grad of `tuning.trainer.make_loss` (scenario U, hclsmc_observer, all 13 gains) over the "
              "forward loss, batch " + str(m["gradient"][0]["batch"]) + f", {meta['args']['grad_dtype']}, "
              f"XLA_FLAGS='{m['gradient'][0].get('xla_flags', '')}'. "
              "Memory: XLA compiled memory analysis (temp buffers) and the peak RSS increase of the "
              "worker process during one call. (With XLA's default CPU fusion emitters the backward pass "
              "compiles several times slower; `--grad-xla-flags ''` measures that.)", "",
              "| horizon [steps] | remat | forward [s] | grad [s] | grad/forward | XLA temp fwd / grad [MiB] | "
              "peak RSS Δ fwd / grad [MiB] | compile fwd / grad [s] |",
              "|---:|---|---:|---:|---:|---:|---:|---:|"]
        for g in m["gradient"]:
            f, gr = g["forward"], g["grad"]
            tm = lambda d: d["memory"].get("temp_size_in_bytes", np.nan) / 2**20
            rs = lambda d: d["rss"].get("delta_kib", np.nan) / 1024
            L.append(f"| {g['n_steps']} | {g['remat'] or 'none'} | {_fmt(f['wall_s'])} | {_fmt(gr['wall_s'])} | "
                     f"{_fmt(g['ratio'])} | {_fmt(tm(f))} / {_fmt(tm(gr))} | {_fmt(rs(f))} / {_fmt(rs(gr))} | "
                     f"{_fmt(f['trace_s'] + f['compile_s'])} / {_fmt(gr['trace_s'] + gr['compile_s'])} |")
        L.append("")
    mj = m["mujoco"]
    if mj:
        L += [f"## MuJoCo {mj['version']} (open loop, same robot, same leg forces)", "",
              "Validation: 0.5 s from scenario U's initial state under the leg forces its closed loop applied "
              "(plus its disturbance d on the central joints), RK4; MuJoCo: Newton solver, tolerance 1e-12, "
              "solref (2·timestep, 1), solimp (0.9999, 0.9999, 0.001), legs' axial inertia 1e-10 kg m².", "",
              "| timestep [s] | max abs Δz [m] | max abs Δα [rad] | max abs Δβ [rad] | Δ / motion range | "
              "final loop violation [m] |", "|---:|---:|---:|---:|---:|---:|"]
        for r in mj["validation"]:
            d = r["max_abs_diff"]
            L.append(f"| {r['timestep']:g} | {_fmt(d[0])} | {_fmt(d[1])} | {_fmt(d[2])} | {_fmt(r['max_rel_diff'])} "
                     f"| {_fmt(r['final_loop_violation_m'])} |")
        L += ["", f"Throughput: timestep 1 ms, RK4, `mujoco.rollout` with {mj['nthread']} threads, vs our open-loop "
              "plant rollout (vmap of lax.scan of RK4 steps) at the same step and batch.", "",
              "| batch | steps | MuJoCo steps/s | ours f64 steps/s | × MuJoCo | ours f32 steps/s | × MuJoCo |",
              "|---:|---:|---:|---:|---:|---:|---:|"]
        o64 = {r["batch"]: r for r in mj.get("ours_open_loop", [])}
        o32 = {r["batch"]: r for r in (m["open_loop_float32"] or [])}
        for r in mj["rollout"]:
            a, b = o64.get(r["batch"], {}), o32.get(r["batch"], {})
            L.append(f"| {r['batch']} | {r['n_steps']} | {_fmt(r['steps_per_s'])} | {_fmt(a.get('steps_per_s'))} | "
                     f"{_fmt(a.get('vs_mujoco'))} | {_fmt(b.get('steps_per_s'))} | {_fmt(b.get('vs_mujoco'))} |")
        o32_1024 = o32.get(1024, {})
        cl = _find(m["throughput"], robot="ups_pu", batch=1024, dtype="float32")
        if o32_1024.get("steps_per_s") and cl:
            L += ["", f"At batch 1024 (float32) our plant alone runs {_fmt(o32_1024['steps_per_s'])} steps/s, "
                  f"the scenario-U closed loop {_fmt(cl['steps_per_s'])}: the controller and the loop "
                  f"bookkeeping cost {_fmt(o32_1024['steps_per_s'] / cl['steps_per_s'])}× the plant."]
        L.append("")
    pn = m["pinocchio"]
    if pn:
        L += [f"## Pinocchio {pn['version']} (constrained forward dynamics, float64)", "",
              "| states | Pinocchio µs/call | ours µs/call (jit, one state) | ours µs/state (vmap batch) | "
              "Pinocchio / ours (vmap) | max rel. diff of ẍ | median rel. diff |",
              "|---:|---:|---:|---:|---:|---:|---:|",
              f"| {pn['n_states']} | {_fmt(pn['pinocchio_us_per_call'])} | {_fmt(pn['ours_jit_single_us_per_call'])} | "
              f"{_fmt(pn['ours_vmap_us_per_state'])} | {_fmt(pn['pinocchio_us_per_call'] / pn['ours_vmap_us_per_state'])} | "
              f"{_fmt(pn['max_rel_diff'])} | {_fmt(pn['median_rel_diff'])} |", ""]
    sp = m["scipy"]
    if sp:
        d = sp["max_abs_diff"]
        L += [f"## NumPy + SciPy {sp['scipy_version']} solve_ivp (scenario U closed loop, float64)", "",
              f"Horizon {sp['horizon_s']:g} s; SciPy: RK45 (rtol 1e-8, atol 1e-10) per 1 ms control period, "
              f"{sp['scipy_nfev_per_period']:.1f} evaluations per period; ours: batch 1, jitted.", "",
              "| SciPy s/rollout | ours s/rollout | SciPy / ours | max abs Δ (z, α, β) |",
              "|---:|---:|---:|---:|",
              f"| {_fmt(sp['scipy']['wall_s'])} | {_fmt(sp['ours']['wall_s'])} | {_fmt(sp['ratio'])} | "
              f"{_fmt(d[0])}, {_fmt(d[1])}, {_fmt(d[2])} |", ""]
    if m["targets"]:
        L += ["## Targets", "", "| target | measured | met | measured / target |", "|---|---:|---|---:|"]
        for t in m["targets"]:
            L.append(f"| {t['target']} | {_fmt(t['measured'])} | {'yes' if t['met'] else 'no'} | {_fmt(t['factor'])} |")
        L.append("")
    if m["failures"]:
        L += ["## Not measured", ""]
        for f in m["failures"]:
            s = f["spec"]
            what = ", ".join(f"{k}={s[k]}" for k in ("task", "robot", "controller", "dtype", "batch", "n_steps", "remat")
                             if k in s)
            L.append(f"- {what}: {f['reason']}")
        L.append("")
    return "\n".join(L)


if __name__ == "__main__":
    main()
