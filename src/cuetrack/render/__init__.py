"""Renderers: tracking renders (silhouette, depth, surface points, visibility, Phi0) and
shaded, textured renders for synthetic sequences. Pure numba/numpy: no GPU, no system GL."""

from cuetrack.render.rasterizer import Rasterization, check_roi, rasterize
from cuetrack.render.tracking import (
    TrackingRender,
    auto_roi,
    render_tracking,
    render_tracking_all,
    signed_distance,
)

__all__ = [
    "Rasterization",
    "TrackingRender",
    "auto_roi",
    "check_roi",
    "rasterize",
    "render_tracking",
    "render_tracking_all",
    "signed_distance",
]
