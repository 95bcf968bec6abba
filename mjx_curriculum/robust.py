"""Perturbed episodes: score knots by how they fare in R nearby environments.

An open-loop jump that lands in one simulation can miss in another that
differs by a few millimetres of box height or a percent of friction (chaos;
docs/fitness.md). With ``FitnessOptions(episodes=R, ...)`` the fitness rolls
each member out in R perturbed copies of the environment, in the same call
(population x R rollouts: the width a GPU has to spare), and scores it by the
mean or a lower quantile of the R utilities.

With ``robust_gate=True`` the fitness also rolls out the nominal episode and
ranks every member that fails the nominal test below every member that passes
it: the score of a passing member is its robust score, that of a failing one
its nominal utility plus ``GATE_OFFSET``. The search then widens a found jump
without trading it for a motion that fares better on average and succeeds
nowhere (an averaged score can prefer a stable pose astride the box to a jump
that lands on one box height only: docs/RESULTS.md).

Each episode's environment is the nominal one with, independently per episode,
drawn uniformly from ``[-1, 1]`` times the option's scale:

- box height: ``+ height_noise`` m (clipped to the task's range);
- friction: ``x (1 + friction_noise * u)``;
- actuator force limits: ``x (1 + force_noise * u)``;
- torso mass and inertia: ``x (1 + mass_noise * u)``.

All members of one call share the R environments (common random numbers:
the ranking compares knots, not luck). The draws depend on ``key`` only; the
same key gives the same episodes.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mjx_curriculum.tasks import EnvParams

__all__ = [
    "GATE_OFFSET",
    "aggregate",
    "episode_envs",
    "gate",
    "is_nominal",
    "rollouts_per_member",
    "validate_noise",
]

SCORES = ("mean", "quantile")
NOISE_FIELDS = ("height_noise", "friction_noise", "force_noise", "mass_noise")
# Added to the nominal utility of a member that fails the nominal test (robust_gate). Utilities of
# rollouts that run are above -1e4 (20 states at < 500 m each); a diverged one is DIVERGED_UTILITY.
GATE_OFFSET = -1.0e6


def validate_noise(options, prefix: str = "") -> None:
    """Raise ``ValueError`` unless ``options``' noise scales are valid (height >= 0; the relative ones in [0, 1))."""
    for name in NOISE_FIELDS:
        value = getattr(options, name)
        relative = name != "height_noise"
        if not (np.isfinite(value) and value >= 0 and (not relative or value < 1)):
            bound = "in [0, 1)" if relative else "finite and >= 0"
            raise ValueError(f"{prefix}{name} must be {bound}, got {value}")


def is_nominal(options) -> bool:
    """True when ``options`` ask for the single unperturbed episode (the paper's fitness)."""
    return options.episodes == 1 and not any(getattr(options, name) for name in NOISE_FIELDS)


def rollouts_per_member(options) -> int:
    """Rollouts one fitness call runs per member: the R episodes, and the nominal one with ``robust_gate``."""
    return options.episodes + int(options.robust_gate)


def episode_envs(key: jax.Array, env: EnvParams, options, max_box_height: float) -> EnvParams:
    """The R perturbed environments around ``env``: an ``EnvParams`` whose leaves have shape ``(R,)``.

    Args:
      key: PRNG key; the only source of the draws.
      env: the nominal environment (scalars, may be traced).
      options: a :class:`~mjx_curriculum.FitnessOptions` (``episodes`` and the noise scales).
      max_box_height: the task's largest box height, m.
    """
    r = options.episodes
    k_height, k_friction, k_force = jax.random.split(key, 3)
    k_mass = jax.random.fold_in(key, 3)  # apart from the split: the older draws stay as they were

    def draw(k):
        return jax.random.uniform(k, (r,), jnp.float32, minval=-1.0, maxval=1.0)

    height = jnp.asarray(env.box_height, jnp.float32) + options.height_noise * draw(k_height)
    return EnvParams(
        box_height=jnp.clip(height, 0.0, max_box_height),
        friction_scale=jnp.asarray(env.friction_scale, jnp.float32)
        * (1.0 + options.friction_noise * draw(k_friction)),
        force_scale=jnp.asarray(env.force_scale, jnp.float32) * (1.0 + options.force_noise * draw(k_force)),
        mass_scale=jnp.asarray(env.mass_scale, jnp.float32) * (1.0 + options.mass_noise * draw(k_mass)),
    )


def aggregate(utility: jax.Array, options) -> jax.Array:
    """One score per member from the episodes' utilities ``(R, pop)``: their mean or lower quantile.

    A diverged episode carries the finite ``DIVERGED_UTILITY``, so the score is
    finite whenever the utilities are; it drags a mean far down, as it should.
    """
    if options.robust_score == "mean":
        return jnp.mean(utility, axis=0)
    # "lower": an observed utility, never an interpolation between a diverged one and a valid one.
    return jnp.quantile(utility, options.robust_quantile, axis=0, method="lower")


def gate(score: jax.Array, nominal_utility: jax.Array, nominal_success: jax.Array) -> jax.Array:
    """The gated score ``(pop,)``: ``score`` where the nominal episode passes, else ``nominal_utility + GATE_OFFSET``.

    Ranks every member that fails the nominal test below every member that passes
    it (unless a passing member's perturbed episode diverged, which drags its
    mean to ``DIVERGED_UTILITY`` scale); among the failing ones, by the nominal
    utility, as the nominal search would.
    """
    return jnp.where(nominal_success, score, nominal_utility + GATE_OFFSET)
