import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_curriculum as mc
from mjx_curriculum import sharding

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def four_devices():
    """Results of tests/scripts/sharded_check.py in a process with 4 forced CPU devices."""
    env = dict(os.environ)
    env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "tests" / "scripts" / "sharded_check.py")],
        env=env,
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_output_sharded_over_four_devices(four_devices):
    assert four_devices["devices_of_output"] == 4


def test_sharded_equals_one_device(four_devices):
    assert four_devices["max_abs_diff"] <= 1e-4


def test_population_not_divisible_is_padded(four_devices):
    assert four_devices["odd_shape"] == [6]
    assert four_devices["odd_max_abs_diff"] <= 1e-4


def test_curriculum_same_on_one_and_four_devices(four_devices):
    np.testing.assert_allclose(
        four_devices["curriculum_best_4"], four_devices["curriculum_best_1"], rtol=1e-4
    )
    assert four_devices["curriculum_knots_max_diff"] <= 1e-3


def test_pad_population():
    x, n = sharding.pad_population(jnp.ones((6, 2)), 4)
    assert n == 6 and x.shape == (8, 2) and float(x[6:].sum()) == 0


def test_mesh_validation(short_laikago):
    with pytest.raises(ValueError, match="Mesh"):
        mc.make_fitness(short_laikago, backend="mjx", mesh="all")
    bad = jax.sharding.Mesh(np.asarray(jax.devices()), ("batch",))
    with pytest.raises(ValueError, match="'pop'"):
        mc.make_fitness(short_laikago, backend="mjx", mesh=bad)
