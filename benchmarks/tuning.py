"""Model and compiler options against MJX speed and physics error.

    python -m benchmarks.tuning                                   # every variant, this machine's defaults
    python -m benchmarks.tuning --variants base it2_ls4 unroll4 --population 4096 \\
        --out benchmarks/results/tuning_h100.json
    python -m benchmarks.tuning --mjx-impl warp --variants base it3_ls4 tol1e-5 ...
    XLA_FLAGS=... python -m benchmarks.tuning --variants base --tag xla-flags ...

Each variant is the task's scene with some options changed (solver iterations,
line search, stopping tolerances, cone, solver, condim of the contacts that only
a failed jump makes, which pairs collide) and/or the time scan's ``unroll``, on
MJX's JAX or Warp implementation (``--mjx-impl``). For each: MJX
env-steps/s at ``--population`` over ``--duration`` s (compile apart, one
warm-up, median of ``--repeats``), and the physics error: the largest qpos
difference over ``--accuracy-duration`` s of calm random knots between the
variant in MJX (float32, this device) and the unmodified scene in float64 C
MuJoCo with the solver run to convergence (iterations 100, ls_iterations 50).
Rewritten scenes keep 6 significant digits (``MjSpec.to_xml``): joint ranges
move by up to 2e-6 rad, far below the errors measured.
Writes JSON; asserts nothing. XLA flags are process-wide: run once per flag set
with ``XLA_FLAGS`` and a ``--tag``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

import mjx_curriculum as mc
from mjx_curriculum import _native
from mjx_curriculum import constants as C

# Contacts other than the feet: shanks on the box, trunk on floor or box (a clean jump rarely makes them).
_FAILURE_GEOMS = {
    "laikago_jump": [f"{leg}_shank" for leg in C.LAIKAGO_LEGS] + ["trunk_collision"],
}

# name -> (scene edits, fitness options). Edits: option fields, or "failure_condim" / "no_shanks".
VARIANTS: dict[str, tuple[dict, dict]] = {
    "base": ({}, {}),
    "it4_ls8": ({"iterations": 4, "ls_iterations": 8}, {}),
    "it4_ls4": ({"iterations": 4, "ls_iterations": 4}, {}),
    "it3_ls4": ({"iterations": 3, "ls_iterations": 4}, {}),
    "it2_ls8": ({"iterations": 2, "ls_iterations": 8}, {}),
    "it2_ls4": ({"iterations": 2, "ls_iterations": 4}, {}),
    "it1_ls4": ({"iterations": 1, "ls_iterations": 4}, {}),
    "it4_ls2": ({"iterations": 4, "ls_iterations": 2}, {}),
    "it3_ls3": ({"iterations": 3, "ls_iterations": 3}, {}),
    "it3_ls2": ({"iterations": 3, "ls_iterations": 2}, {}),
    # Looser stopping tests: a solve that converges stops early (Warp per world, JAX's once all have).
    "tol1e-5": ({"tolerance": 1e-5}, {}),
    "ls_tol0.1": ({"ls_tolerance": 0.1}, {}),
    "cg": ({"solver": mujoco.mjtSolver.mjSOL_CG}, {}),
    "sparse": ({"jacobian": mujoco.mjtJacobian.mjJAC_SPARSE}, {}),
    "elliptic": ({"cone": mujoco.mjtCone.mjCONE_ELLIPTIC}, {}),
    "failure_condim1": ({"failure_condim": 1}, {}),
    "no_shanks": ({"no_shanks": True}, {}),
    "unroll2": ({}, {"unroll": 2}),
    "unroll4": ({}, {"unroll": 4}),
    "unroll8": ({}, {"unroll": 8}),
    "unroll10": ({}, {"unroll": 10}),
    "unroll50": ({}, {"unroll": 50}),
    "condim1_it4_ls4": ({"failure_condim": 1, "iterations": 4, "ls_iterations": 4}, {}),
    "condim1_it2_ls4": ({"failure_condim": 1, "iterations": 2, "ls_iterations": 4}, {}),
}


def variant_task(task: mc.Task, edits: dict, folder: Path) -> mc.Task:
    """``task`` with its scene rewritten by ``edits`` into ``folder`` (the task itself if none)."""
    if not edits:
        return task
    spec = mujoco.MjSpec.from_file(str(task.scene))
    for field, value in edits.items():
        if field == "failure_condim":
            for name in _FAILURE_GEOMS.get(task.name, []):
                spec.geom(name).condim = value
        elif field == "no_shanks":
            for leg in C.LAIKAGO_LEGS:
                shank = spec.geom(f"{leg}_shank")
                shank.contype = shank.conaffinity = 0
        else:
            setattr(spec.option, field, value)
    path = folder / f"{task.name}_{abs(hash(tuple(sorted(edits.items()))))}.xml"
    path.write_text(spec.to_xml())
    return dataclasses.replace(task, scene=path)


def measure(task: mc.Task, options: dict, population: int, duration: float, repeats: int) -> dict:
    timed = dataclasses.replace(task, duration=duration)
    fitness = mc.make_fitness(timed, 20, "mjx", **options)
    knots = 0.2 * jax.random.normal(jax.random.PRNGKey(1), (population, *fitness.knot_shape))
    env = jnp.float32(0.4)
    t0 = time.perf_counter()
    compiled = jax.jit(fitness).lower(knots, env).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(knots, env))
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(knots + 0.01 * i, env))
        times.append(time.perf_counter() - t0)
    steps = population * timed.num_steps * timed.n_substeps
    return {"steps_per_s": steps / statistics.median(times), "all_seconds": times, "compile_s": compile_s}


def physics_error(base: mc.Task, task: mc.Task, options: dict, duration: float, members: int = 4) -> float:
    """Largest |qpos| difference from the converged float64 C reference of the unmodified scene."""
    short = dataclasses.replace(task, duration=duration)
    fitness = mc.make_fitness(short, 20, "mjx", **options)
    knots = 0.15 * jax.random.normal(jax.random.PRNGKey(0), (members, *fitness.knot_shape))
    traj = np.asarray(jax.jit(lambda k: fitness.metrics(k, 0.2, trajectory=True).trajectory)(knots))
    ref_task = dataclasses.replace(base, duration=duration)
    ctrl = np.asarray(ref_task.action_to_ctrl(mc.decode(fitness.basis, knots)))
    return max(
        float(
            np.max(
                np.abs(traj[i] - _native.mj_step_qpos(ref_task, ctrl[i], iterations=100, ls_iterations=50))
            )
        )
        for i in range(members)
    )


def main(argv=None) -> int:
    on_accel = jax.default_backend() != "cpu"
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="laikago_jump")
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), help=f"any of: {' '.join(VARIANTS)}")
    p.add_argument("--population", type=int, default=4096 if on_accel else 32)
    p.add_argument("--duration", type=float, default=1.0, help="episode length for the timing, s")
    p.add_argument("--accuracy-duration", type=float, default=0.4, help="episode length for the error, s")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument(
        "--mjx-impl",
        choices=("jax", "warp"),
        default="jax",
        help="MJX's implementation for every variant (FitnessOptions.mjx_impl)",
    )
    p.add_argument("--tag", default="", help="label stored with each row (e.g. the XLA flags' name)")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/tuning.json"))
    args = p.parse_args(argv)
    unknown = [v for v in args.variants if v not in VARIANTS]
    if unknown:
        print(f"error: unknown variants {unknown}; valid: {' '.join(VARIANTS)}", file=sys.stderr)
        return 2
    if args.population < 1 or args.repeats < 1 or args.duration <= 0 or args.accuracy_duration <= 0:
        print(
            "error: --population, --repeats, --duration and --accuracy-duration must be positive",
            file=sys.stderr,
        )
        return 2
    try:
        base = mc.tasks.get(args.task)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    header = {
        "task": args.task,
        "population": args.population,
        "duration": args.duration,
        "accuracy_duration": args.accuracy_duration,
        "jax": jax.__version__,
        "mujoco": mujoco.__version__,
    }
    xla_flags = os.environ.get("XLA_FLAGS", "")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    # Rows accumulate across runs (one process per XLA flag set writes into the same file).
    rows = json.loads(args.out.read_text()).get("rows", []) if args.out.exists() else []
    print(f"{'variant':<18} {'steps/s':>11} {'compile s':>9} {'max qpos err':>12}")
    with tempfile.TemporaryDirectory() as tmp:
        # MjSpec.to_xml writes the whole model (includes resolved, builtin textures only).
        folder = Path(tmp)
        for name in args.variants:
            edits, options = VARIANTS[name]
            options = {**options, "mjx_impl": args.mjx_impl}
            if ("failure_condim" in edits or "no_shanks" in edits) and args.task not in _FAILURE_GEOMS:
                continue
            task = variant_task(base, edits, folder)
            row = {
                "variant": name,
                "tag": args.tag,
                "xla_flags": xla_flags,
                # Enums and counts as integers, tolerances as floats.
                "edits": {k: v if isinstance(v, float) else int(v) for k, v in edits.items()},
                **options,
            }
            row.update(measure(task, options, args.population, args.duration, args.repeats))
            row["max_qpos_error"] = physics_error(base, task, options, args.accuracy_duration)
            row["device_kind"] = jax.devices()[0].device_kind
            rows.append(row)
            print(
                f"{name:<18} {row['steps_per_s']:>11.4g} {row['compile_s']:>9.1f} {row['max_qpos_error']:>12.2e}",
                flush=True,
            )
            # Written after every row: a run cut short keeps what it measured.
            args.out.write_text(json.dumps({**header, "rows": rows}, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
