"""Object models: rigid meshes and articulated bodies (mesh + kinematic tree + labels)."""

from cuetrack.model.body import ELBOW_JOINTS, KNEE_JOINTS, BodyShape, build_body_model
from cuetrack.model.mesh import (
    Model,
    load_mesh,
    load_model,
    load_skeleton,
    save_model,
    save_skeleton,
)

__all__ = [
    "ELBOW_JOINTS",
    "KNEE_JOINTS",
    "BodyShape",
    "Model",
    "build_body_model",
    "load_mesh",
    "load_model",
    "load_skeleton",
    "save_model",
    "save_skeleton",
]
