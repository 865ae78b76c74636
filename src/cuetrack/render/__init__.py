"""Renderers: tracking renders (silhouette, depth, surface points, visibility, Phi0) and
shaded, textured renders for synthetic sequences. Pure numba/numpy: no GPU, no system GL."""

from cuetrack.render.rasterizer import Rasterization, check_roi, rasterize
from cuetrack.render.shaded import Lighting, ShadedRender, fit_background, render_shaded
from cuetrack.render.tracking import (
    TrackingRender,
    auto_roi,
    project_model,
    render_tracking,
    render_tracking_all,
    signed_distance,
)

__all__ = [
    "Lighting",
    "Rasterization",
    "ShadedRender",
    "TrackingRender",
    "auto_roi",
    "check_roi",
    "fit_background",
    "project_model",
    "rasterize",
    "render_shaded",
    "render_tracking",
    "render_tracking_all",
    "signed_distance",
]
