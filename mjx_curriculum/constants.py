"""Names shared by the MJCF scenes and the code: one place to change them."""

from __future__ import annotations

import importlib.resources
import os
from pathlib import Path

# Scene element names (both scenes use them).
OBSTACLE_GEOM = "obstacle"
FLOOR_GEOM = "floor"
GOAL_SITE = "goal"
TORSO_SITE = "torso"
SIDE_CAMERA = "side"
HOME_KEY = "home"

# Laikago.
LAIKAGO_TRUNK = "trunk"
LAIKAGO_LEGS = ("FR", "FL", "RR", "RL")
LAIKAGO_JOINTS = tuple(f"{leg}_{part}" for leg in LAIKAGO_LEGS for part in ("hip", "thigh", "calf"))
LAIKAGO_FEET = tuple(f"{leg}_foot" for leg in LAIKAGO_LEGS)
LAIKAGO_BODY_GEOMS = ("trunk_collision",)  # whose touching the box is timed (not a leg)

# Half-cheetah.
CHEETAH_TORSO = "torso"
CHEETAH_JOINTS = ("bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot")
CHEETAH_BODY_GEOMS = ("torso", "head")

# Smallest box the scene keeps (m): below it the box sinks so its top is at h.
MIN_BOX_THICKNESS = 0.01

MODELS_ENV_VAR = "MJX_CURRICULUM_MODELS"


def models_dir() -> Path:
    """Folder holding ``<robot>/scene.xml``.

    Resolution order: ``$MJX_CURRICULUM_MODELS``; the ``models/`` folder of a
    source checkout (editable install); the copy shipped inside the wheel as
    ``mjx_curriculum/models``.
    """
    override = os.environ.get(MODELS_ENV_VAR)
    if override:
        return Path(override)
    checkout = Path(__file__).resolve().parent.parent / "models"
    if (checkout / "laikago" / "scene.xml").is_file():
        return checkout
    shipped = Path(str(importlib.resources.files("mjx_curriculum") / "models"))
    if (shipped / "laikago" / "scene.xml").is_file():
        return shipped
    raise FileNotFoundError(
        f"cannot find the MJCF models: looked in {checkout} and {shipped}; "
        f"set ${MODELS_ENV_VAR} to the folder that holds laikago/scene.xml"
    )
