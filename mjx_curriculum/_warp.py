"""MJX's Warp implementation (``impl="warp"``): the model, and the data for a population.

MuJoCo Warp runs each physics stage as a CUDA kernel over every world at once, where MJX's JAX
implementation runs it as XLA ops. Selected by ``FitnessOptions(mjx_impl="warp")``; needs the
``warp-lang`` package (the ``warp`` extra). What differs from the JAX implementation:

- Warp allocates its contact and constraint buffers once, for all worlds: a population's data
  holds ``batch`` times the contacts one world can have. The capacities here are the JAX
  implementation's own (every collision pair's largest contact count, and the constraint rows
  those contacts and the joint limits make), so no contact is ever dropped for want of room.
- On a GPU the kernels of a step are replayed as one staged CUDA graph (``graph_mode``).
- The scenes run fewer solver iterations than MuJoCo's default on purpose (``Task.solver``);
  Warp's notice for each step that reaches the limit is turned off, its notices of buffer
  overflows are kept.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import io

import jax
import mujoco

from mjx_curriculum._mjx import mjx

__all__ = ["available", "check_available", "data", "model"]


def available() -> bool:
    """Whether the ``warp-lang`` package is installed."""
    return importlib.util.find_spec("warp") is not None


def check_available() -> None:
    """Raise ``ImportError`` with the install line when ``warp-lang`` is missing."""
    if not available():
        raise ImportError("mjx_impl='warp' needs the warp-lang package: pip install 'mjx_curriculum[warp]'")


def _overflow_types():
    # Warp's own modules print on import; only their notices are silenced.
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType
    return OverflowType


@functools.cache
def model(mj_model: mujoco.MjModel) -> mjx.Model:
    """The Warp ``mjx.Model`` of a compiled C model (cached per model object)."""
    check_available()
    import warp

    overflow = _overflow_types()
    # On a GPU, staged CUDA-graph capture (inputs copied to fixed buffers, one graph replayed): on
    # one H100, 11x the steps/s of MJX's default mode (benchmarks/NOTES.md item 33). Warp's CPU
    # calls have no graphs: MJX's default there.
    mode = warp.JaxCallableGraphMode.WARP_STAGED if jax.default_backend() == "gpu" else None
    with jax.ensure_compile_time_eval():
        m = mjx.put_model(mj_model, impl="warp", graph_mode=mode)
    warn = int(m.opt._impl.warn_overflow) & ~int(overflow.ITERATIONS | overflow.LS_ITERATIONS)
    return m.replace(opt=m.opt.replace(_impl=m.opt._impl.replace(warn_overflow=warn)))


@functools.cache
def _capacity(mj_model: mujoco.MjModel) -> tuple[int, int]:
    """``(contacts, constraint rows)`` one world can have, as MJX's JAX implementation counts them."""
    with jax.ensure_compile_time_eval():
        d = mjx.make_data(mj_model, impl="jax")
    return int(d._impl.contact.dist.shape[0]), int(d._impl.efc_J.shape[0])


@functools.cache
def data(mj_model: mujoco.MjModel, batch: int) -> mjx.Data:
    """One world's Warp ``mjx.Data`` with contact room for ``batch`` worlds (cached)."""
    check_available()
    ncon, nefc = _capacity(mj_model)
    with jax.ensure_compile_time_eval():
        return mjx.make_data(mj_model, impl="warp", naconmax=max(1, batch * ncon), njmax=max(1, nefc))
