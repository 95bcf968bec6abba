"""Shared fixtures: short-horizon tasks and fitness functions compiled once per session."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import logging
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import jax
import pytest

import mjx_curriculum as mc

# Short horizons keep the suite CPU-sized; physics and interfaces are the same as the full tasks.
SHORT = 0.4  # s: 200 Laikago steps, 80 cheetah steps


@pytest.fixture(scope="session")
def laikago():
    return mc.tasks.get("laikago_jump")


@pytest.fixture(scope="session")
def cheetah():
    return mc.tasks.get("half_cheetah_jump")


@pytest.fixture(scope="session")
def short_laikago(laikago):
    return dataclasses.replace(laikago, duration=SHORT)


@pytest.fixture(scope="session")
def short_cheetah(cheetah):
    return dataclasses.replace(cheetah, duration=SHORT)


@pytest.fixture(scope="session")
def mjx_fitness(short_laikago):
    """MJX fitness on the short Laikago task and one shared jitted metrics function (with trajectory)."""
    fitness = mc.make_fitness(short_laikago, 20, "mjx")
    return fitness, jax.jit(functools.partial(fitness.metrics, trajectory=True))


@pytest.fixture(scope="session")
def native_fitness(short_laikago):
    fitness = mc.make_fitness(short_laikago, 20, "native")
    return fitness, jax.jit(functools.partial(fitness.metrics, trajectory=True))


class CompileCounter:
    """Counts XLA backend compilations while active."""

    EVENT = "/jax/core/compile/backend_compile_duration"

    def __init__(self):
        self.count = 0

    def __call__(self, event, duration, **kwargs):
        if event == self.EVENT:
            self.count += 1


@pytest.fixture
def count_compiles():
    @contextlib.contextmanager
    def counting():
        counter = CompileCounter()
        jax.monitoring.register_event_duration_secs_listener(counter)
        try:
            yield counter
        finally:
            jax.monitoring.unregister_event_duration_listener(counter)

    return counting


@pytest.fixture
def compiled_names(caplog):
    """Names of the functions XLA compiles while the test runs (from jax's compile log)."""
    previous = jax.config.jax_log_compiles
    jax.config.update("jax_log_compiles", True)
    caplog.set_level(logging.WARNING, logger="jax._src.interpreters.pxla")

    def names():
        return [m.split("Compiling ")[1].split(" ")[0] for m in caplog.messages if m.startswith("Compiling ")]

    yield names
    jax.config.update("jax_log_compiles", previous)


@pytest.fixture(scope="session")
def mujoco_warning():
    """A function that makes C MuJoCo log one warning, as a diverging member's simulation does."""
    import mujoco

    m = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='.1'/></body></worldbody></mujoco>"
    )

    def diverge():  # a huge velocity: MuJoCo warns and resets the state
        d = mujoco.MjData(m)
        d.qvel[:] = 1e30
        mujoco.mj_step(m, d)

    return diverge
