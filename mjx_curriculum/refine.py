"""Gradient refinement of a found trajectory through the differentiable MJX rollout.

After CMA-ES, a stage's best knots can be refined by gradient ascent (optax,
Adam by default) on

    R(k) = J(k) - smoothness_weight * S(k),    S(k) = sum_i ||k_{i+1} - k_i||^2  (rad^2)

where ``J`` is the paper's utility and ``S`` the squared differences of
consecutive knots (a smoother action trajectory has a smaller S).

The gradient comes from MJX in one of two modes. ``"reverse"`` (default):
reverse mode through MJX with one constraint-solver iteration (reverse mode
cannot differentiate MJX's solver ``while_loop``; see
``FitnessOptions.iterations``), a surrogate of the scoring physics, one
backward pass per step. ``"forward"``: forward mode (``jax.jacfwd``) through
the run's own solver settings, the exact gradient of the MJX utility, at the
cost of one tangent rollout per parameter (batched, like a population). Every
iterate is then scored by the run's own fitness (on the run's backend), and the
best-scoring iterate is what refinement returns: a gradient that does not help
the real objective is never accepted. A non-finite value or gradient stops the
descent at the last good iterate.

Long contact-rich horizons make the gradient explode: ``gradient_window``
cuts it every that many control steps (truncated backpropagation through
time), and the norm is clipped at ``max_grad_norm`` before the update.

``make_refiner`` returns a pure function; the caller jits it (the curriculum
does, once per run).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from mjx_curriculum import fitness as fitness_lib
from mjx_curriculum import robust
from mjx_curriculum.tasks import EnvParams, Task

__all__ = ["MODES", "OPTIMIZERS", "RefineConfig", "RefineTrace", "make_refiner", "smoothness"]

MODES = ("reverse", "forward")
OPTIMIZERS: dict[str, Callable[[float], optax.GradientTransformation]] = {
    "adam": optax.adam,
    "sgd": optax.sgd,
}


@dataclasses.dataclass(frozen=True)
class RefineConfig:
    """Gradient refinement of a stage's best knots (off unless a config is given).

    Attributes:
      steps: optimiser steps.
      learning_rate: the optimiser's step size, knot units (rad for the Laikago).
      optimizer: ``"adam"`` (default) or ``"sgd"``.
      max_grad_norm: the gradient's global norm is clipped to this before the update.
      smoothness_weight: weight of ``S(k)`` in the refined objective (0: utility only).
      gradient_window: cut the gradient through the physics state every this many
        control steps (truncated backpropagation); default none (the whole episode).
      mode: ``"reverse"`` (one-iteration surrogate, one backward pass) or
        ``"forward"`` (exact, one tangent per parameter); see the module docstring.
    """

    steps: int = 20
    learning_rate: float = 1e-2
    optimizer: str = "adam"
    max_grad_norm: float = 1.0
    smoothness_weight: float = 0.0
    gradient_window: int | None = None
    mode: str = "reverse"

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"unknown refine mode {self.mode!r}; valid: {', '.join(MODES)}")
        if not isinstance(self.steps, int) or self.steps < 1:
            raise ValueError(f"refine steps must be an integer >= 1, got {self.steps!r}")
        for name in ("learning_rate", "max_grad_norm"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"refine {name} must be > 0, got {value!r}")
        if not (math.isfinite(self.smoothness_weight) and self.smoothness_weight >= 0):
            raise ValueError(f"refine smoothness_weight must be >= 0, got {self.smoothness_weight!r}")
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"unknown refine optimizer {self.optimizer!r}; valid: {', '.join(OPTIMIZERS)}")
        if self.gradient_window is not None and (
            not isinstance(self.gradient_window, int) or self.gradient_window < 1
        ):
            raise ValueError(f"refine gradient_window must be an integer >= 1, got {self.gradient_window!r}")


class RefineTrace(NamedTuple):
    """What one refinement did. Shapes for ``steps`` = S.

    Attributes:
      knots: ``(N, action_dim)`` the best-scoring iterate (the input if none beat it).
      score: the refined objective R of ``knots`` under the scoring fitness.
      initial_score: R of the input knots under the scoring fitness.
      utility: J of ``knots``; ``initial_utility`` that of the input.
      smoothness: S of ``knots``; ``initial_smoothness`` that of the input, rad^2.
      grad_norms: ``(S,)`` the surrogate gradient's norm at each step, before clipping
        (NaN for steps after a non-finite one).
      scores: ``(S,)`` R of each step's new iterate under the scoring fitness.
      surrogate: ``(S,)`` R of each step's iterate under the differentiable surrogate.
      finite: every gradient and surrogate value was finite.
      improved: ``knots`` differs from the input (an iterate scored higher).
    """

    knots: jax.Array
    score: jax.Array
    initial_score: jax.Array
    utility: jax.Array
    initial_utility: jax.Array
    smoothness: jax.Array
    initial_smoothness: jax.Array
    grad_norms: jax.Array
    scores: jax.Array
    surrogate: jax.Array
    finite: jax.Array
    improved: jax.Array


def smoothness(knots: jax.Array) -> jax.Array:
    """``S = sum_i ||k_{i+1} - k_i||^2`` over the knots ``(..., N, action_dim)``: ``(...)``, rad^2."""
    return jnp.sum(jnp.square(jnp.diff(knots, axis=-2)), axis=(-2, -1))


def make_refiner(
    task: Task,
    num_points: int,
    config: RefineConfig,
    fitness_options: fitness_lib.FitnessOptions | None = None,
    scoring: fitness_lib.Fitness | None = None,
    surrogate: fitness_lib.Fitness | None = None,
) -> Callable[[jax.Array, EnvParams], RefineTrace]:
    """A pure ``refine(knots (N, action_dim), env) -> RefineTrace`` (see the module docstring).

    Args:
      task: the task.
      num_points: N.
      config: the :class:`RefineConfig`.
      fitness_options: the utility's options (weights, sampling); the surrogate
        takes them with one solver iteration and ``config.gradient_window``.
      scoring: the fitness that scores iterates (default: MJX with ``fitness_options``).
      surrogate: the differentiable fitness the gradient comes from (default: MJX
        with ``fitness_options`` and ``config.gradient_window``; in reverse mode
        with one solver iteration).
    """
    options = fitness_options or fitness_lib.FitnessOptions()
    if not robust.is_nominal(options):
        raise ValueError("refinement supports the nominal fitness only (episodes=1, no noise)")
    if surrogate is None:
        # The gradient comes from MJX's JAX implementation (Warp's kernels have none).
        surrogate_options = dataclasses.replace(
            options, gradient_window=config.gradient_window, mjx_impl="jax"
        )
        if config.mode == "reverse":
            surrogate_options = dataclasses.replace(surrogate_options, iterations=1)
        surrogate = fitness_lib.make_fitness(task, num_points, "mjx", options=surrogate_options)
    scoring = scoring or fitness_lib.make_fitness(task, num_points, "mjx", options=options)
    optimizer = optax.chain(
        optax.clip_by_global_norm(config.max_grad_norm), OPTIMIZERS[config.optimizer](config.learning_rate)
    )
    w = config.smoothness_weight

    def objective(fit: fitness_lib.Fitness, knots: jax.Array, env: EnvParams) -> tuple[jax.Array, jax.Array]:
        utility = fit.metrics(knots[None], env).utility[0]
        return utility - w * smoothness(knots), utility

    def refine(knots: jax.Array, env: EnvParams) -> RefineTrace:
        env = EnvParams.of(env)
        knots = jnp.asarray(knots, jnp.float32)
        score0, utility0 = objective(scoring, knots, env)
        surrogate_score = lambda k: objective(surrogate, k, env)[0]  # noqa: E731
        if config.mode == "reverse":
            value_and_grad = jax.value_and_grad(surrogate_score)
        else:

            def value_and_grad(k):
                # One tangent per parameter, batched; the primal rollout is shared by all of them.
                basis = jnp.eye(k.size, dtype=k.dtype).reshape(k.size, *k.shape)
                values, tangents = jax.vmap(lambda t: jax.jvp(surrogate_score, (k,), (t,)))(basis)
                return values[0], tangents.reshape(k.shape)

        def step(carry, _):
            params, opt_state, best, ok = carry
            value, grad = value_and_grad(params)
            finite = ok & jnp.isfinite(value) & jnp.all(jnp.isfinite(grad))
            # optax minimises: descend on -R.
            updates, new_opt_state = optimizer.update(-jnp.where(finite, grad, 0.0), opt_state, params)
            new_params = optax.apply_updates(params, updates)
            score, utility = objective(scoring, new_params, env)
            better = finite & jnp.isfinite(score) & (score > best[1])
            best = jax.tree.map(
                lambda new, old: jnp.where(better, new, old), (new_params, score, utility), best
            )
            keep = lambda new, old: jnp.where(finite, new, old)  # noqa: E731
            carry = (keep(new_params, params), jax.tree.map(keep, new_opt_state, opt_state), best, finite)
            norm = jnp.where(finite, optax.global_norm(grad), jnp.nan)
            return carry, (norm, jnp.where(finite, score, jnp.nan), jnp.where(finite, value, jnp.nan))

        init = (knots, optimizer.init(knots), (knots, score0, utility0), jnp.asarray(True))
        (_, _, (best_knots, best_score, best_utility), finite), (norms, scores, values) = jax.lax.scan(
            step, init, None, length=config.steps
        )
        return RefineTrace(
            knots=best_knots,
            score=best_score,
            initial_score=score0,
            utility=best_utility,
            initial_utility=utility0,
            smoothness=smoothness(best_knots),
            initial_smoothness=smoothness(knots),
            grad_norms=norms,
            scores=scores,
            surrogate=values,
            finite=finite,
            improved=best_score > score0,
        )

    return refine
