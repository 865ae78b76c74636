"""cuetrack: combined region- and motion-based 3D pose tracking.

Implements Brox, Rosenhahn, Gall and Cremers, *Combined Region- and Motion-based 3D
Tracking of Rigid and Articulated Objects*, IEEE TPAMI 32(3), 2010.

Data flow: cues (region, flow, SIFT) -> :class:`Correspondences` -> fusion weights
(Section V) -> weighted Gauss-Newton over twists (Section II, Eqs. 4-5).
"""

__version__ = "0.1.0"

from cuetrack.correspondences import Correspondences
from cuetrack.errors import (
    ConfigError,
    CuetrackError,
    FileFormatError,
    InputError,
    ModelError,
    ShapeError,
)

__all__ = [
    "ConfigError",
    "Correspondences",
    "CuetrackError",
    "FileFormatError",
    "InputError",
    "ModelError",
    "ShapeError",
    "__version__",
]
