"""MJX's Warp implementation (``impl="warp"``): the model, and the data for a population.

MuJoCo Warp runs each physics stage as a CUDA kernel over every world at once, where MJX's JAX
implementation runs it as XLA ops. Selected by ``FitnessOptions(mjx_impl="warp")``; needs the
``warp-lang`` package (the ``warp`` extra). What differs from the JAX implementation:

- Warp allocates its contact and constraint buffers once, for all worlds: a population's data
  holds ``batch`` times the contacts one world can have. The capacities here are the JAX
  implementation's own (every collision pair's largest contact count, and the constraint rows
  those contacts and the joint limits make), so no contact is ever dropped for want of room.
- On a GPU the kernels of a step are replayed as one staged CUDA graph (``graph_mode``).
- Warp's kinematics never moves the world body's geoms: :func:`with_static_geoms` puts them where
  an edited model (the resized box) has them, in the data a rollout starts from.
- :func:`steps` runs several control steps in one call into Warp. Every call first points the
  staged graph's copies at each of the step's buffers, from Python, and copies them; MJX's own
  ``mjx.step`` pays that for every physics step: about half a millisecond a call at 4096 worlds on
  an H200, most of it whatever the population (``benchmarks/NOTES.md`` item 62).
- The scenes run fewer solver iterations than MuJoCo's default on purpose (``Task.solver``);
  Warp's notice for each step that reaches the limit is turned off, its notices of buffer
  overflows are kept.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import inspect
import io

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_curriculum._mjx import mjx

__all__ = ["available", "check_available", "data", "model", "steps", "with_static_geoms"]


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


def with_static_geoms(model: mjx.Model, data: mjx.Data) -> mjx.Data:
    """``data`` with the world body's geoms where ``model`` puts them (the box ``with_env`` moved).

    MuJoCo Warp's kinematics never moves the geoms of the world body: their world positions stay
    those ``make_data`` took from the compiled model, whatever a traced edit of ``geom_pos`` says
    (C MuJoCo and MJX's JAX implementation recompute them every step). The world body sits at the
    origin unrotated, so a world geom's world position is its ``geom_pos``.
    """
    static = np.flatnonzero(np.asarray(model.geom_bodyid) == 0)
    return data.replace(geom_xpos=data.geom_xpos.at[static].set(model.geom_pos[static]))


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


def _forward_module():
    # MJX's generated binding of one Warp step: its shim sets MuJoCo Warp's model and data from the
    # flattened buffers and calls ``mjwarp.step``; ``_step_jax_impl`` builds that call. Both are
    # private to the pinned mujoco-mjx version (pyproject.toml): checked here, one clear error.
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco.mjx.warp import ffi, forward
    for name in ("_step_shim", "_step_jax_impl", "mjwarp"):
        if not hasattr(forward, name):
            raise ImportError(
                f"mujoco.mjx.warp.forward has no {name}: mjx_impl='warp' needs the mujoco-mjx version "
                "that pyproject.toml pins"
            )
    return ffi, forward


class _ChunkedWarp:
    """Stands in for the ``mujoco_warp`` module inside MJX's step shim: ``step`` runs a chunk."""

    def __init__(self, real, run):
        self._real, self.step = real, run

    def __getattr__(self, name):
        return getattr(self._real, name)


@functools.cache
def _chunk_shim(substeps: int):
    """A Warp callable body: MJX's step shim whose one step becomes ``K`` control steps.

    Takes the shim's arguments, then ``ctrl_seq`` ``(K, nworld, nu)``, and writes the state after
    each control step into the outputs ``qpos_seq`` ``(K, nworld, nq)`` and ``qvel_seq``
    ``(K, nworld, nv)``. Each control step copies its controls into the data, then runs
    ``substeps`` physics steps: inside one CUDA graph, so nothing returns to the host between them.
    """
    import warp as wp

    _, forward = _forward_module()
    params = list(inspect.signature(forward._step_shim).parameters.values())

    def shim(*args):
        *step_args, ctrl_seq, qpos_seq, qvel_seq = args
        real = forward.mjwarp

        def run(m, d):
            for k in range(ctrl_seq.shape[0]):
                wp.copy(d.ctrl, ctrl_seq[k])
                for _ in range(substeps):
                    real.step(m, d)
                wp.copy(qpos_seq[k], d.qpos)
                wp.copy(qvel_seq[k], d.qvel)

        forward.mjwarp = _ChunkedWarp(real, run)
        try:
            forward._step_shim(*step_args)
        finally:
            forward.mjwarp = real

    extra = [
        inspect.Parameter(name, inspect.Parameter.POSITIONAL_OR_KEYWORD, annotation=wp.array3d(dtype=float))
        for name in ("ctrl_seq", "qpos_seq", "qvel_seq")
    ]
    shim.__signature__ = inspect.Signature(params + extra)
    shim.__name__ = shim.__qualname__ = f"mjx_curriculum_chunk_{substeps}"
    return shim


def _chunk_call(m: mjx.Model, d: mjx.Data, ctrl: jax.Array, substeps: int):
    """One call into Warp on data laid out by world: ``ctrl`` ``(nworld, K, nu)``."""
    ffi, forward = _forward_module()
    nworld, k, _ = ctrl.shape
    nq, nv = d.qpos.shape[-1], d.qvel.shape[-1]
    make = ffi.jax_callable_variadic_tuple
    seqs = []

    def chunked(func, num_outputs=1, output_dims=None, stage_in_argnames=(), stage_out_argnames=(), **kw):
        if func is not forward._step_shim:
            raise RuntimeError("mujoco.mjx.warp's step called an unexpected Warp function")
        call = make(
            _chunk_shim(substeps),
            num_outputs=num_outputs + 2,
            output_dims={**(output_dims or {}), "qpos_seq": (k, nworld, nq), "qvel_seq": (k, nworld, nv)},
            # Staged: copied in and out on every call, as the graph's buffers must be.
            stage_in_argnames=set(stage_in_argnames or ()) | {"ctrl_seq"},
            stage_out_argnames=set(stage_out_argnames or ()) | {"qpos_seq", "qvel_seq"},
            **kw,
        )

        def bound(*args):
            out = call(*args, jnp.swapaxes(ctrl, 0, 1).astype(jnp.float32))
            seqs.extend(out[-2:])
            return out[:-2]

        return bound

    ffi.jax_callable_variadic_tuple = chunked
    try:
        d = forward._step_jax_impl(m, d)
    finally:
        ffi.jax_callable_variadic_tuple = make
    if len(seqs) != 2:
        raise RuntimeError("mujoco.mjx.warp's step did not make exactly one Warp call")
    return d, jnp.swapaxes(seqs[0], 0, 1), jnp.swapaxes(seqs[1], 0, 1)


@functools.cache
def _steps_fn(substeps: int):
    ffi, _ = _forward_module()

    @jax.custom_batching.custom_vmap
    def run(m, d, ctrl):
        # One world's data (MJX's marshalling adds its world axis), or, inside the batching rule,
        # data with every world on one axis: ``ctrl`` ``(..., K, nu)`` has the same worlds.
        lead, seqs = ctrl.shape[:-2], []

        def call(m_, d_):
            d_, qpos, qvel = _chunk_call(m_, d_, ctrl.reshape(-1, *ctrl.shape[-2:]), substeps)
            seqs.extend((qpos, qvel))
            return d_

        d = ffi.marshal_jax_warp_callable(call)(m, d)
        return (d, *(x.reshape(*lead, *x.shape[-2:]) for x in seqs))

    @run.def_vmap
    def run_vmap(axis_size, in_batched, m, d, ctrl):
        if not in_batched[2]:
            ctrl = jnp.broadcast_to(ctrl, (axis_size, *ctrl.shape))
        lead = ctrl.shape[:-2]
        seqs = []

        def flat(unused_axis_size, is_batched, m_, d_, ctrl_):
            # MJX's marshalling has put every world of every enclosing vmap on one axis.
            d_, qpos, qvel = run(m_, d_, ctrl_.reshape(-1, *ctrl_.shape[-2:]))
            seqs.extend((qpos.reshape(*lead, *qpos.shape[-2:]), qvel.reshape(*lead, *qvel.shape[-2:])))
            return d_, is_batched[1]

        d, d_batched = ffi.marshal_custom_vmap(flat)(axis_size, in_batched, m, d, ctrl)
        return (d, *seqs), (d_batched, True, True)

    return run


def steps(
    m: mjx.Model, d: mjx.Data, ctrl: jax.Array, substeps: int = 1
) -> tuple[mjx.Data, jax.Array, jax.Array]:
    """``K`` control steps of Warp data in one call: what ``K`` rounds of ``mjx.step`` give.

    Args:
      m: a Warp model (:func:`model`, fields edited as ``tasks.with_env`` does).
      d: one world's Warp data (:func:`data`); under ``jax.vmap`` as ``mjx.step`` is.
      ctrl: ``(K, nu)`` controls, one row per control step.
      substeps: physics steps per control step.

    Returns:
      The data after the ``K`` steps, and the ``(K, nq)`` positions and ``(K, nv)`` velocities
      after each control step.
    """
    return _steps_fn(substeps)(m, d, ctrl)
