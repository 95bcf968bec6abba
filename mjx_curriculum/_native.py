"""MuJoCo's C rollout behind ``jax.pure_callback`` (the "native" backend).

One persistent thread pool (``mujoco.rollout.Rollout``) with one ``MjData`` per
thread runs the whole population on every CPU core in float64. The callback
returns only what the shared utility code needs: the qpos trajectory at control
steps (float32) and the per-step largest |qvel|.
"""

from __future__ import annotations

import atexit
import copy
import dataclasses
import os
import threading

import jax
import jax.numpy as jnp
import mujoco
import mujoco.rollout
import numpy as np

from mjx_curriculum import tasks as tasks_lib

# Members per C rollout call: bounds the float64 state buffer (chunk x steps x nstate).
_CHUNK = 256

_lock = threading.Lock()


def num_threads() -> int:
    """Threads of the native pool: ``$MJX_CURRICULUM_THREADS`` or every core."""
    value = os.environ.get("MJX_CURRICULUM_THREADS")
    if value:
        return max(1, int(value))
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


class _Runner:
    """Per-task host state: a private MjModel copy, per-thread MjData, the initial state."""

    def __init__(self, task: tasks_lib.Task):
        self.task = task
        self.model = _copy_model(task.mj_model)
        self.nthread = num_threads()
        self.datas = [mujoco.MjData(self.model) for _ in range(self.nthread)]
        data = mujoco.MjData(self.model)
        mujoco.mj_resetDataKeyframe(self.model, data, task._ids["key"])
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.initial_state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, data, self.initial_state, spec)
        self.pool = mujoco.rollout.Rollout(nthread=self.nthread)

    def run(self, ctrl: np.ndarray, env: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
        """Roll out ``ctrl`` ``(pop, steps, nu)``; return qpos ``(pop, steps, nq)`` and max|qvel| ``(pop, steps)``."""
        task, model = self.task, self.model
        tasks_lib.apply_env_host(model, tasks_lib.EnvParams(*env), task)
        sub = task.n_substeps
        pop, steps, _ = ctrl.shape
        nq, nv = model.nq, model.nv
        qpos = np.empty((pop, steps, nq), np.float32)
        speed = np.empty((pop, steps), np.float32)
        for start in range(0, pop, _CHUNK):
            stop = min(pop, start + _CHUNK)
            control = np.repeat(np.asarray(ctrl[start:stop], np.float64), sub, axis=1)
            state, _ = self.pool.rollout(model, self.datas, self.initial_state[None], control)
            state = state[:, sub - 1 :: sub]
            with np.errstate(invalid="ignore", over="ignore"):
                qpos[start:stop] = state[..., 1 : 1 + nq]
                speed[start:stop] = np.max(np.abs(state[..., 1 + nq : 1 + nq + nv]), axis=-1)
        return qpos, speed


def _copy_model(model: mujoco.MjModel) -> mujoco.MjModel:
    return copy.copy(model)


_runners: dict[int, _Runner] = {}


def _runner(task: tasks_lib.Task) -> _Runner:
    with _lock:
        key = id(task)
        if key not in _runners:
            _runners[key] = _Runner(task)
        return _runners[key]


def rollout(task: tasks_lib.Task, ctrl: jax.Array, env: tasks_lib.EnvParams) -> tuple[jax.Array, jax.Array]:
    """qpos ``(pop, steps, nq)`` and max|qvel| ``(pop, steps)`` from the C rollout, callable under jit."""
    pop, steps, _ = ctrl.shape
    nq = task.mj_model.nq
    out = (
        jax.ShapeDtypeStruct((pop, steps, nq), jnp.float32),
        jax.ShapeDtypeStruct((pop, steps), jnp.float32),
    )
    # In EnvParams' field order.
    env_vec = jnp.stack([jnp.asarray(getattr(env, f.name), jnp.float32) for f in dataclasses.fields(env)])

    def host(ctrl_np, env_np):
        runner = _runner(task)
        with _lock:  # one MjModel per task: env edits and rollouts must not interleave
            return runner.run(np.asarray(ctrl_np), tuple(float(v) for v in np.asarray(env_np)))

    return jax.pure_callback(host, out, ctrl.astype(jnp.float32), env_vec, vmap_method="sequential")


def mj_step_qpos(
    task: tasks_lib.Task,
    ctrl: np.ndarray,
    iterations: int | None = None,
    ls_iterations: int | None = None,
    env: tasks_lib.EnvParams | None = None,
) -> np.ndarray:
    """Reference: a plain float64 ``mj_step`` loop over one control sequence ``(steps, nu)``.

    Returns qpos ``(steps + 1, nq)``, the initial state first. Solver iterations may be
    overridden (e.g. run to convergence) without touching the task's shared model; ``env``
    sets the box height and scales (default: the scene as written, box at its tallest).
    """
    model = _copy_model(task.mj_model)
    if env is not None:
        tasks_lib.apply_env_host(model, env, task)
    if iterations is not None:
        model.opt.iterations = iterations
    if ls_iterations is not None:
        model.opt.ls_iterations = ls_iterations
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, task._ids["key"])
    out = [data.qpos.copy()]
    for u in np.asarray(ctrl, np.float64):
        data.ctrl[:] = u
        for _ in range(task.n_substeps):
            mujoco.mj_step(model, data)
        out.append(data.qpos.copy())
    return np.array(out)


def _shutdown() -> None:
    for runner in _runners.values():
        try:
            runner.pool.close()
        except Exception:
            pass


atexit.register(_shutdown)
