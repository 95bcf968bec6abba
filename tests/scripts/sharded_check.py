"""Run with XLA_FLAGS=--xla_force_host_platform_device_count=4: sharded MJX fitness and curriculum checks.

Prints one JSON line with what it measured; tests/test_sharding.py asserts on it.
"""

import dataclasses
import json

import jax
import numpy as np

import mjx_curriculum as mc
from mjx_curriculum import sharding

assert jax.device_count() == 4, jax.devices()
task = dataclasses.replace(mc.tasks.get("half_cheetah_jump"), duration=0.1)
one = sharding.population_mesh(jax.devices()[:1])
four = sharding.population_mesh()
f1 = mc.make_fitness(task, 20, "mjx", mesh=one)
f4 = mc.make_fitness(task, 20, "mjx", mesh=four)
knots = 0.2 * jax.random.normal(jax.random.PRNGKey(0), (8, 20, 6))
u1 = jax.jit(f1)(knots, 0.2)
u4 = jax.jit(f4)(knots, 0.2)
odd = knots[:6]
u4_odd = jax.jit(f4)(odd, 0.2)
config = mc.CurriculumConfig(
    heights=(0.0, 0.05), generations=2, population=8, backend="mjx", seed=1, continue_on_failure=True
)
r1 = mc.run_curriculum(task, config, mesh=one)
r4 = mc.run_curriculum(task, config, mesh=four)
print(
    json.dumps(
        {
            "devices_of_output": len(u4.sharding.device_set),
            "max_abs_diff": float(np.max(np.abs(np.asarray(u1) - np.asarray(u4)))),
            "odd_shape": list(u4_odd.shape),
            "odd_max_abs_diff": float(np.max(np.abs(np.asarray(u1)[:6] - np.asarray(u4_odd)))),
            "curriculum_best_1": [s.best_utility for s in r1.stages],
            "curriculum_best_4": [s.best_utility for s in r4.stages],
            "curriculum_knots_max_diff": float(
                max(
                    np.max(np.abs(a.best_knots - b.best_knots))
                    for a, b in zip(r1.stages, r4.stages, strict=True)
                )
            ),
        }
    )
)
