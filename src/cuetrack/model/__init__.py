"""Object models: rigid meshes and articulated bodies (mesh + kinematic tree + labels)."""

from cuetrack.model.mesh import Model, load_mesh, load_model, load_skeleton, save_model, save_skeleton

__all__ = ["Model", "load_mesh", "load_model", "load_skeleton", "save_model", "save_skeleton"]
