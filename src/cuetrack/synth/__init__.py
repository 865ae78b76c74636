"""Synthetic sequences with ground truth: analogues of the paper's experiments (Section VI).

- :mod:`~cuetrack.synth.objects` — procedural and shipped object models;
- :mod:`~cuetrack.synth.trajectories` — smooth seeded motions (object, turntable, camera);
- :mod:`~cuetrack.synth.rigs` — stereo, single and ring camera rigs;
- :mod:`~cuetrack.synth.degradations` — noise, blur, motion blur, JPEG, uniform-noise pixels,
  subsampling, dynamic light;
- :mod:`~cuetrack.synth.scenes` — scene recipes rendered into sequence folders;
- :mod:`~cuetrack.synth.human` — articulated human-body scenes (running, waving; Section VI-B);
- :mod:`~cuetrack.synth.presets` — the named presets (``list_presets``, ``write_preset``).
"""

from cuetrack.synth.degradations import Degradations, subsample_sequence
from cuetrack.synth.human import GreyDegradations, dark_clothing, on_the_spot
from cuetrack.synth.presets import build_preset, list_presets, write_preset
from cuetrack.synth.rigs import ring_rig, single_camera, stereo_rig
from cuetrack.synth.scenes import BackgroundPlane, Scene, SceneObject, render_frame, write_scene
from cuetrack.synth.trajectories import moving_camera

__all__ = [
    "BackgroundPlane",
    "Degradations",
    "GreyDegradations",
    "Scene",
    "SceneObject",
    "build_preset",
    "dark_clothing",
    "list_presets",
    "moving_camera",
    "on_the_spot",
    "render_frame",
    "ring_rig",
    "single_camera",
    "stereo_rig",
    "subsample_sequence",
    "write_preset",
    "write_scene",
]
