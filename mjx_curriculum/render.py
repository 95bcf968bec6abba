"""Offscreen pictures of a scene or a rollout (``mujoco.Renderer``, the scene's low side camera).

Frames are drawn from qpos trajectories that the scoring backend itself
produced (``Fitness.metrics(..., trajectory=True)``): open-loop jumps are
chaotic, so a replay on another backend could show a different motion.
Set ``MUJOCO_GL=egl`` (or ``osmesa``) before importing mujoco on a headless host.
"""

from __future__ import annotations

import copy
from pathlib import Path

import imageio.v2 as imageio
import mujoco
import numpy as np

from mjx_curriculum import constants as C
from mjx_curriculum import tasks as tasks_lib

__all__ = ["filmstrip", "render_frames", "save_gif", "save_still"]


# Half-width the pictures draw the obstacle with, m (it is 2 m in the physics, so nothing walks
# round it). The low side camera would otherwise look at the box's near face, 2 m in front of the
# robot, which hides the legs below the box top. Found Laikago jumps swing their feet out to
# |y| = 0.40 m (hip abduction), inside the drawn box.
DRAWN_OBSTACLE_HALF_WIDTH = 0.55


def _model(task: tasks_lib.Task, env: tasks_lib.EnvParams) -> mujoco.MjModel:
    model = copy.copy(task.mj_model)
    tasks_lib.apply_env_host(model, env, task)
    box = task._ids["box"]
    model.geom_size[box, 1] = min(model.geom_size[box, 1], DRAWN_OBSTACLE_HALF_WIDTH)
    if float(env.box_height) < C.MIN_BOX_THICKNESS:
        # Flat ground: the sunk slab's top is flush with the floor and would z-fight with it.
        model.geom_rgba[task._ids["box"], 3] = 0.0
    return model


def render_frames(
    task: tasks_lib.Task,
    qpos: np.ndarray,
    env: tasks_lib.EnvParams | float = 0.0,
    width: int = 640,
    height: int = 360,
) -> np.ndarray:
    """RGB frames ``(frames, height, width, 3)`` uint8 of a qpos trajectory ``(frames, nq)``."""
    env = tasks_lib.EnvParams.of(env)
    model = _model(task, env)
    data = mujoco.MjData(model)
    frames = []
    with mujoco.Renderer(model, height, width) as renderer:
        for q in np.asarray(qpos, np.float64):
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=C.SIDE_CAMERA)
            frames.append(renderer.render().copy())
    return np.stack(frames)


def save_still(task: tasks_lib.Task, path: str | Path, env: tasks_lib.EnvParams | float = 0.0) -> Path:
    """A PNG of the scene at the home keyframe."""
    frames = render_frames(task, task.home_qpos[None], env, width=960, height=540)
    path = Path(path)
    imageio.imwrite(path, frames[0])
    return path


def save_gif(frames: np.ndarray, path: str | Path, fps: float) -> Path:
    path = Path(path)
    imageio.mimsave(path, list(frames), duration=1.0 / fps, loop=0)
    return path


def filmstrip(frames: np.ndarray, path: str | Path, count: int = 6, columns: int = 3) -> Path:
    """``count`` evenly spaced frames tiled ``columns`` wide into one PNG."""
    idx = np.linspace(0, len(frames) - 1, count).round().astype(int)
    tiles = [frames[i] for i in idx]
    rows = [np.concatenate(tiles[r : r + columns], axis=1) for r in range(0, count, columns)]
    width = rows[0].shape[1]
    rows = [np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0)), constant_values=255) for r in rows]
    path = Path(path)
    imageio.imwrite(path, np.concatenate(rows, axis=0))
    return path
