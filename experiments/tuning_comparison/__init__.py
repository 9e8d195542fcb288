"""Gradient tuning vs CMA-ES, random search and Optuna's TPE at equal rollout budgets.

    python -m experiments.tuning_comparison                 # default: 3UPS/PU, budget 2000, 5 seeds
    python -m experiments.tuning_comparison --full --docs   # + 3-RRC (135 and 10 parameters), budget 8000

The rules are the tuning CLI's (:func:`tuning.cli.build_setup`, the one definition both
use): drives in the loop (the spec's actuator limits), the design variables with their
hard bounds (:mod:`tuning.transforms`), the CLI's default loss weights per robot (with the
peak-demand ``saturation`` and ``failure`` terms), term norms at the starting gains, and the
noisy training sampler at the Monte-Carlo levels (``spec.noise_std``, ``spec.initial_error``,
inertia mismatch, disturbances). Every method minimises the same training loss over the same
unconstrained θ (θ = 0 is the hand-tuned start) and every candidate is projected onto the
same box before it is evaluated (``clip(θ, lo, hi)``, :func:`tuning.transforms.project`).

Methods (:mod:`.methods`):

* ``gradient`` — projected L-BFGS with an Armijo backtracking line search on the training
  loss: direction ``d = −H g`` (two-loop recursion, memory 10, on the free variables: those
  not at a bound the gradient pushes against), trial steps ``t = 1, ½, ¼, …`` until
  ``f(P(θ + t d)) ≤ f(θ) + 10⁻⁴ gᵀ(P(θ + t d) − θ)``. No learning rate: L-BFGS's step 1 is
  scaled by the measured curvature ``sᵀy / yᵀy``; the first step (no curvature yet, and after
  a reset of the memory) is the steepest descent of the trust region ``|Δθ|∞ ≤ σ``,
  ``d = −σ sign(g)`` on the free variables (σ: the black-box methods' initial search scale),
  and every step is capped at ``|Δθ|∞ ≤ 1`` (a factor e on a log variable). Each line-search
  trial is a TAPED forward evaluation of the batch (``jax.vjp`` of the loss with every control
  step checkpointed), so each accepted point's gradient costs the pullback alone.
  Where the search fails along the steepest descent too (a kink of the piecewise-smooth loss,
  or a gradient that does not predict the loss), it restarts from the incumbent perturbed by
  ``0.3 σ · N(0, I)`` with an empty memory (the scale halves after every restart that found no
  new incumbent) instead of stopping with budget left.
  The gradient is ``tuning.trainer.value_and_grad(loss, grad_mode)`` (the tuner's).
* ``cma_es`` — ``cma`` (σ₀ = σ, default population λ = 4 + ⌊3 ln P⌋); a generation is ONE
  ``vmap``-ped call over λ × batch; CMA-ES is told ``f(P(x)) + ‖x − P(x)‖²`` (so it learns
  the box), the evaluation itself is at ``P(x)``.
* ``random_search`` — θ = P(σ·N(0, I)) around the start, in chunks of λ per call.
* ``tpe`` — Optuna's TPE sampler (multivariate, constant liar, λ trials asked per call) in
  the box ``[max(lo, −R), min(hi, R)]``, R = 1 (optional extra ``compare``; skipped with a
  message when optuna is absent).

Cost in forward-rollout equivalents: a black-box evaluation of the batch costs ``B``; a
value-and-gradient ``B · r`` where ``r`` = median warm time of the jitted value-and-gradient /
median warm time of the jitted forward loss of the same batch; a taped trial
``B · max(1, r_tape)`` and its pullback ``B · r_pull``, timed the same way; all measured in
the run per seed and recorded (``timing``). Every method starts with the
hand-tuned gains as its incumbent at 0 rollouts (their training loss is known: the term
norms are taken there). The held-out batch (a separate draw of the same family, never used to
choose) is evaluated for each new incumbent and not counted in the budget.

Read-offs (:mod:`.run`), per problem, seed s and method m: ``H_{m,s}(B)`` = held-out loss of
the incumbent chosen by TRAINING loss among the points evaluated with at most B rollouts
(never a minimum over held-out values). ``L*_s`` = the lowest held-out loss of any method's
incumbent on seed s (same batches for all methods) up to the largest budget;
``rollouts_to_10pct`` = the first cost at which ``H_{m,s} ≤ 1.1 · L*_s`` (null if it never is
within the budget). Medians over seeds count null as +∞ (a median that is +∞ is null);
non-finite evaluations and evaluations with a diverged rollout are counted per seed.

Writes ``results/tuning_comparison/``: ``metrics.json``, ``loss_vs_rollouts_<problem>.png``,
``table.md`` and ``runs/<problem>/<seed>-<method>.json`` (one per finished run, with the run
hash: a rerun with the same options skips them; ``--fresh`` recomputes).
"""

from experiments.tuning_comparison.run import build_parser, main  # noqa: E402  (the package's entry point)

__all__ = ["build_parser", "main"]
