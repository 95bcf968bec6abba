"""How high can the robot lift its trunk? A capability measure of the actuators, per force limit.

    python -m benchmarks.jump_height                               # Laikago, force scales 1, 1.25, 1.5
    python -m benchmarks.jump_height --force-scales 1 2 --population 64 --generations 100 \\
        --out jump_height.json

A curriculum that stalls below a tall box may have met the robot's strength,
not the search's limit. This study asks the actuators alone: CMA-ES over the
task's own knots (the same RBF action map, servos and mirror) maximises the
trunk's highest point over a ``--duration`` s episode on flat ground (the box
sunk), ``Metrics.max_height``, m above the floor. A member whose trunk tilts
past ``--min-upright`` (the lowest cos of its tilt, ``Metrics.min_uprightness``)
scores its height less 1 m, so a flip does not count as height. It starts at
the zero knots (the home pose held) with step size ``--sigma``, and runs the
same search, the same key, for each ``--force-scales`` value: every actuator's
force limit times that scale (``EnvParams.force_scale``, a traced argument, so
one compile serves every scale).

The native backend (C MuJoCo, float64, at ``--native-iterations``) scores it
by default; ``--backend mjx`` on a GPU. Prints one row per scale and writes
JSON: the machine, the options, the home pose's standing height (the trunk's
height at the end of an episode with the home pose held; ``rise_m`` is measured
from it), and per scale the best height, its uprightness, the best per
generation and the wall time (the first scale's includes the one compile). A
search's best is a lower bound on what the actuators can do, not their limit.
Asserts nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import mjx_curriculum as mc
from benchmarks.height_tolerance import add_native_iterations
from benchmarks.throughput import machine_info, write_result
from mjx_curriculum.config import STRATEGIES

TILT_COST_M = 1.0  # taken from the height of a member that tilts past --min-upright


def make_search(fitness: mc.Fitness, population: int, generations: int, sigma: float, min_upright: float):
    """A jitted ``(key, force_scale) -> (best_knots, best_per_generation)``: CMA-ES on the trunk's peak.

    Args:
      fitness: the task's fitness; its ``metrics`` scores each member.
      population: members per generation.
      generations: generations of the search (a ``lax.scan``).
      sigma: initial step size, knot units (rad).
      min_upright: lowest cos of the trunk's tilt before a member's height is docked.

    Returns:
      The function; its outputs are ``(N, action_dim)`` knots, rad, and ``(generations,)`` heights, m.
    """
    n, a = fitness.knot_shape
    strategy = STRATEGIES["CMA_ES"](population_size=population, solution=jnp.zeros(n * a, jnp.float32))
    params = strategy.default_params.replace(std_init=jnp.asarray(sigma, jnp.float32))

    def score(x, env):
        m = fitness.metrics(x.reshape(-1, n, a), env)
        upright = m.min_uprightness >= min_upright
        return jnp.where(m.diverged, -jnp.inf, m.max_height - jnp.where(upright, 0.0, TILT_COST_M))

    def search(key, force_scale):
        env = mc.EnvParams(box_height=0.0, force_scale=force_scale)
        key, k_init = jax.random.split(key)
        state = strategy.init(k_init, jnp.zeros(n * a, jnp.float32), params)

        def generation(carry, k):
            state, best_x, best = carry
            k_ask, k_tell = jax.random.split(k)
            x, state = strategy.ask(k_ask, state, params)
            h = score(x, env)
            state, _ = strategy.tell(k_tell, x, -jnp.nan_to_num(h, neginf=-1e3), state, params)
            i = jnp.argmax(h)
            better = h[i] > best
            carry = (state, jnp.where(better, x[i], best_x), jnp.where(better, h[i], best))
            return carry, jnp.maximum(best, h[i])

        init = (state, jnp.zeros(n * a, jnp.float32), jnp.asarray(-jnp.inf, jnp.float32))
        (_, best_x, _), curve = jax.lax.scan(generation, init, jax.random.split(key, generations))
        return best_x.reshape(n, a), curve

    return jax.jit(search)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n\n".join(__doc__.split("\n\n")[1:]) if __doc__ else None,
    )
    p.add_argument("--task", default="laikago_jump", choices=mc.tasks.names())
    p.add_argument("--force-scales", type=float, nargs="+", default=[1.0, 1.25, 1.5])
    p.add_argument("--population", type=int, default=64)
    p.add_argument("--generations", type=int, default=100)
    p.add_argument("--sigma", type=float, default=0.3, help="initial step size, rad (0.3)")
    p.add_argument("--duration", type=float, default=1.5, help="episode length, s (1.5)")
    p.add_argument("--min-upright", type=float, default=0.5, help="lowest cos of the trunk's tilt (0.5)")
    p.add_argument("--backend", choices=["native", "mjx"], default="native")
    p.add_argument("--seed", type=int, default=0)
    add_native_iterations(p)
    p.add_argument("--out", type=Path)
    args = p.parse_args(argv)
    problems = []
    if args.population < 2:
        problems.append("--population must be at least 2")
    if args.generations < 1:
        problems.append("--generations must be at least 1")
    if any(not s > 0 for s in args.force_scales):
        problems.append("--force-scales must be positive")
    if not (args.sigma > 0 and args.duration > 0):
        problems.append("--sigma and --duration must be positive")
    if not -1.0 <= args.min_upright <= 1.0:
        problems.append("--min-upright is a cosine, in [-1, 1]")
    if problems:
        print(f"error: {'; '.join(problems)}", file=sys.stderr)
        return 2
    try:
        options = mc.FitnessOptions(native_iterations=args.native_iterations)
        task = dataclasses.replace(mc.tasks.get(args.task), duration=args.duration)
        fitness = mc.make_fitness(task, 20, args.backend, options=options)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    search = make_search(fitness, args.population, args.generations, args.sigma, args.min_upright)
    home = fitness.metrics(jnp.zeros((1, *fitness.knot_shape), jnp.float32), 0.0)
    home_height = float(home.final_position[0, 2])
    key = jax.random.key(args.seed)
    rows = []
    print(
        f"{args.task}: trunk standing at {home_height:.3f} m (home pose held); population {args.population}, "
        f"{args.generations} generations, {args.duration} s, backend {args.backend}"
    )
    print("force scale   best trunk peak m   rise m   min upright   time s")
    for scale in args.force_scales:
        t0 = time.perf_counter()
        knots, curve = search(key, jnp.asarray(scale, jnp.float32))
        curve = np.asarray(curve)
        m = fitness.metrics(knots[None], mc.EnvParams(box_height=0.0, force_scale=scale))
        peak, upright = float(m.max_height[0]), float(m.min_uprightness[0])
        seconds = time.perf_counter() - t0
        print(f"{scale:11.3f}   {peak:17.3f}   {peak - home_height:6.3f}   {upright:11.3f}   {seconds:6.1f}")
        rows.append(
            {
                "force_scale": scale,
                "best_peak_m": peak,
                "rise_m": peak - home_height,
                "min_uprightness": upright,
                "upright": upright >= args.min_upright,
                "best_per_generation_m": [float(v) for v in curve],
                "best_knots": np.asarray(knots).tolist(),
                "time_s": seconds,
            }
        )
    if args.out is not None:
        options_out = {k: v for k, v in vars(args).items() if k != "out"}
        result = {"machine": machine_info(), "options": options_out, "standing_m": home_height, "rows": rows}
        write_result(args.out, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
