"""Articulated human body model, paper Sections II-A (kinematic chain, Eq. 2) and VI-B.

The paper tracks people with a surface mesh driven by a kinematic tree of zero-pitch revolute
joints (Eq. 2); its full-body model has 26 joint angles plus the 6 global degrees of freedom.
:func:`build_body_model` returns a :class:`~cuetrack.model.mesh.Model` of that kind:

* **Skin**: the CC0 MakeHuman "hm08" base body in the Apache-2.0 *Anny* body-only topology
  (watertight, genus 0), in three resolutions: ``"low"`` (615 vertices), ``"medium"`` (1229,
  the default for tracking) and ``"high"`` (12272). Every vertex belongs rigidly to one of 13
  segments (``SEGMENT_NAMES``): the segment whose MakeHuman skinning bones give it the largest
  summed weight.
* **Skeleton**: 26 revolute joints (``BODY_JOINTS``) whose points come from the MakeHuman rig.
  Ball joints (spine, neck, shoulders, hips) are three revolute joints with one common point and
  orthonormal axes, chained parent to child (no intermediate segments are needed: segments and
  joints are separate lists in :class:`~cuetrack.geometry.chain.KinematicTree`). Elbows and knees
  have one joint, ankles two.

Conventions (rest pose = all angles zero):

* Model frame: metres, **z up**, the body **faces -y**, its left side is **+x**; the origin is the
  midpoint of the two hip joints (so ``object2world`` places the pelvis). Feet are at
  ``z = -BodyInfo.pelvis_height``.
* Rest pose: the MakeHuman **A-pose** (standing, arms 40 degrees from the body, elbows bent
  47 degrees, knees 8 degrees, palms inward, legs slightly apart).
* Signs: positive angle = flexion for ``*_flex``, ``*_knee``, ``*_elbow`` (for ``spine``/``neck``:
  bending forward; ankle: plantarflexion = toes down); abduction (away from the midline) for
  ``*_abd``; internal rotation for limb ``*_twist``; bending/turning to the body's left for
  ``spine_bend``/``spine_twist``/``neck_*``; inversion (sole turned inward) for ``*_ankle_inv``.
  Angles are relative to the A-pose: the elbow is straight at ``-BodyInfo.elbow_rest_flexion``.

A ball joint's three angles are intrinsic Euler angles about its axes in the order listed
(flex, abd/bend, twist): R = R_1(theta_1) R_2(theta_2) R_3(theta_3), which is what the chain
exp(theta_1 xi_1^) exp(theta_2 xi_2^) exp(theta_3 xi_3^) of Eq. (2) computes. The middle angle is
kept within ±90 degrees by the limits, away from the parameterisation's singularity.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from cuetrack.errors import ConfigError, FileFormatError, InputError, ModelError
from cuetrack.geometry.chain import Joint, KinematicTree, Segment
from cuetrack.model.mesh import Model

__all__ = [
    "BODY_JOINTS",
    "ELBOW_JOINTS",
    "KNEE_JOINTS",
    "RESOLUTIONS",
    "SEGMENT_NAMES",
    "BodyInfo",
    "BodyShape",
    "body_info",
    "build_body_model",
    "derive_body_data",
    "joint_indices",
    "lower_body_joints",
    "upper_body_joints",
]

SEGMENT_NAMES = (
    "pelvis",
    "torso",
    "head",
    "l_upper_arm",
    "l_forearm",
    "r_upper_arm",
    "r_forearm",
    "l_thigh",
    "l_shin",
    "l_foot",
    "r_thigh",
    "r_shin",
    "r_foot",
)
"""The 13 rigid segments; ``pelvis`` is the root. Forearms include the hands."""

KNEE_JOINTS = ("l_knee", "r_knee")
"""Knee flexion joints (Table II's knee angles)."""

ELBOW_JOINTS = ("l_elbow", "r_elbow")
"""Elbow flexion joints (Table II's elbow angles)."""

RESOLUTIONS = {"low": 615, "medium": 1229, "high": 12272}
"""Available skin resolutions and their vertex counts."""

_BALL = ("flex", "bend", "twist")
_SHOULDER = ("flex", "abd", "twist")
_HIP = ("flex", "abd", "twist")


def _joint_names() -> tuple[str, ...]:
    names = [f"spine_{a}" for a in _BALL] + [f"neck_{a}" for a in _BALL]
    for side in "lr":
        names += [f"{side}_shoulder_{a}" for a in _SHOULDER] + [f"{side}_elbow"]
    for side in "lr":
        names += [f"{side}_hip_{a}" for a in _HIP] + [f"{side}_knee", f"{side}_ankle_flex", f"{side}_ankle_inv"]
    return tuple(names)


BODY_JOINTS = _joint_names()
"""The 26 joint names in the tree's order (parents first)."""

# Joint limits in radians, relative to the A-pose rest (see the module docstring for signs).
# Elbow and knee limits are set from the rest geometry in build_body_model.
_LIMITS = {
    "spine_flex": (-0.45, 0.9),
    "spine_bend": (-0.45, 0.45),
    "spine_twist": (-0.6, 0.6),
    "neck_flex": (-0.7, 0.8),
    "neck_bend": (-0.6, 0.6),
    "neck_twist": (-1.2, 1.2),
    "shoulder_flex": (-1.0, 2.8),
    "shoulder_abd": (-0.9, 1.5),
    "shoulder_twist": (-1.4, 1.4),
    "hip_flex": (-0.5, 2.0),
    "hip_abd": (-0.5, 0.9),
    "hip_twist": (-0.7, 0.7),
    "ankle_flex": (-0.7, 0.9),
    "ankle_inv": (-0.35, 0.45),
}
_ELBOW_MAX_FLEXION = 2.5  # 143 degrees from straight
_KNEE_MAX_FLEXION = 2.45  # 140 degrees from straight

# Segment groups for BodyShape keys; a full segment name (``l_thigh``) overrides its group.
_SHAPE_GROUPS = ("pelvis", "torso", "head", "upper_arm", "forearm", "thigh", "shin", "foot")

# MakeHuman bones -> our segments (bones not listed inherit their parent's segment).
_BONE_SEGMENTS = {
    "root": "pelvis",
    "pelvis.L": "pelvis",
    "pelvis.R": "pelvis",
    "spine05": "pelvis",
    "spine04": "pelvis",
    "spine03": "torso",
    "spine02": "torso",
    "spine01": "torso",
    "breast.L": "torso",
    "breast.R": "torso",
    "clavicle.L": "torso",
    "clavicle.R": "torso",
    "shoulder01.L": "torso",
    "shoulder01.R": "torso",
    "neck01": "head",
    "neck02": "head",
    "neck03": "head",
    "head": "head",
}
for _side, _s in (("L", "l"), ("R", "r")):
    _BONE_SEGMENTS.update(
        {
            f"upperarm01.{_side}": f"{_s}_upper_arm",
            f"upperarm02.{_side}": f"{_s}_upper_arm",
            f"lowerarm01.{_side}": f"{_s}_forearm",
            f"lowerarm02.{_side}": f"{_s}_forearm",
            f"wrist.{_side}": f"{_s}_forearm",
            f"upperleg01.{_side}": f"{_s}_thigh",
            f"upperleg02.{_side}": f"{_s}_thigh",
            f"lowerleg01.{_side}": f"{_s}_shin",
            f"lowerleg02.{_side}": f"{_s}_shin",
            f"foot.{_side}": f"{_s}_foot",
        }
    )

# Rig landmarks: name -> MakeHuman joint cubes whose centroids are averaged.
_LANDMARK_CUBES = {
    "hip_center": ("joint-l-upper-leg", "joint-r-upper-leg"),
    "spine": ("joint-spine-3",),
    "neck": ("joint-neck",),
    "head": ("joint-head",),
    "head_top": ("joint-head-2",),
}
for _s in "lr":
    _LANDMARK_CUBES.update(
        {
            f"{_s}_shoulder": (f"joint-{_s}-shoulder",),
            f"{_s}_elbow": (f"joint-{_s}-elbow",),
            f"{_s}_wrist": (f"joint-{_s}-hand",),
            f"{_s}_hip": (f"joint-{_s}-upper-leg",),
            f"{_s}_knee": (f"joint-{_s}-knee",),
            f"{_s}_ankle": (f"joint-{_s}-ankle",),
            f"{_s}_toe": (f"joint-{_s}-foot-1",),
        }
    )

# Segment -> (pivot landmark, distal landmark defining its long axis, landmarks it carries).
_SEGMENT_GEOMETRY = {
    "pelvis": ("hip_center", None, ("spine", "l_hip", "r_hip")),
    "torso": ("spine", "neck", ("neck", "head", "l_shoulder", "r_shoulder")),
    "head": ("neck", "head_top", ("head_top",)),
}
for _s in "lr":
    _SEGMENT_GEOMETRY.update(
        {
            f"{_s}_upper_arm": (f"{_s}_shoulder", f"{_s}_elbow", (f"{_s}_elbow",)),
            f"{_s}_forearm": (f"{_s}_elbow", f"{_s}_wrist", (f"{_s}_wrist",)),
            f"{_s}_thigh": (f"{_s}_hip", f"{_s}_knee", (f"{_s}_knee",)),
            f"{_s}_shin": (f"{_s}_knee", f"{_s}_ankle", (f"{_s}_ankle",)),
            f"{_s}_foot": (f"{_s}_ankle", f"{_s}_toe", (f"{_s}_toe",)),
        }
    )

_DATA_FOLDER = Path(__file__).resolve().parent.parent / "data" / "body"


# -- shape ----------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class BodyShape:
    """Body proportions of a subject.

    Parameters
    ----------
    height : float or None
        Standing height in metres (sole to top of the head in the rest pose). None keeps the
        template's 1.666 m.
    length_scales : mapping of str to float
        Factors on segment lengths along each segment's long axis. Keys are groups
        (``pelvis``, ``torso``, ``head``, ``upper_arm``, ``forearm``, ``thigh``, ``shin``,
        ``foot``) or segment names (``l_thigh``) which override their group. Default 1.
    girth_scales : mapping of str to float
        Factors on the thickness perpendicular to each segment's long axis; same keys. A wider
        torso also moves the shoulders apart, a wider pelvis the hips. Default 1.

    Notes
    -----
    Proportions are applied first, then the whole body is scaled uniformly to ``height``: length
    scales change proportions, ``height`` sets the size. The deformation blends the per-segment
    affine maps with the template's smooth skinning weights, so the skin stays smooth and closed.
    """

    height: float | None = None
    length_scales: Mapping[str, float] = field(default_factory=dict)
    girth_scales: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self):
        if self.height is not None and not (np.isfinite(self.height) and 0.3 <= self.height <= 3.0):
            raise ConfigError(f"expected a height in [0.3, 3.0] m for `height`, got {self.height}")
        for attribute in ("length_scales", "girth_scales"):
            value = getattr(self, attribute)
            if not isinstance(value, Mapping):
                raise ConfigError(f"expected a mapping for `{attribute}`, got {type(value).__name__}")
            for key, scale in value.items():
                if key not in _SHAPE_GROUPS and key not in SEGMENT_NAMES:
                    raise ConfigError(
                        f"expected a key in {_SHAPE_GROUPS + SEGMENT_NAMES} for `{attribute}`, got `{key}`"
                    )
                if not (isinstance(scale, (int, float, np.floating)) and np.isfinite(scale) and 0.2 <= scale <= 5.0):
                    raise ConfigError(f"expected a factor in [0.2, 5] for `{attribute}['{key}']`, got {scale}")
            object.__setattr__(self, attribute, dict(value))

    def scale_of(self, segment: str, attribute: str) -> float:
        """The factor for ``segment`` from ``length_scales`` or ``girth_scales``."""
        table = getattr(self, attribute)
        group = segment[2:] if segment[:2] in ("l_", "r_") else segment
        return float(table.get(segment, table.get(group, 1.0)))


@dataclass(frozen=True)
class BodyInfo:
    """Geometry of a built body model (model frame, metres, radians).

    Attributes
    ----------
    landmarks : dict of str to (3,) float
        Joint centres and end points (``hip_center``, ``spine``, ``neck``, ``head_top``,
        ``l_shoulder``, ``l_elbow``, ``l_hip``, ``l_knee``, ``l_ankle``, ``l_hand_tip``,
        ``l_toe_tip``, and ``r_*``).
    bone_directions : dict of str to (3,) float
        Unit long axis of every segment in the rest pose (feet: the horizontal toe direction).
    pelvis_height : float
        Height of the origin (hip centre) above the soles in the rest pose.
    height : float
        Standing height, sole to top of the head.
    elbow_rest_flexion, knee_rest_flexion : float
        Flexion of elbow/knee in the A-pose (mean of both sides); angle ``-rest`` is straight.
    """

    landmarks: dict
    bone_directions: dict
    pelvis_height: float
    height: float
    elbow_rest_flexion: float
    knee_rest_flexion: float


def _unit(vector) -> np.ndarray:
    vector = np.asarray(vector, dtype=np.float64)
    return vector / np.linalg.norm(vector)


def _perpendicular(vector, reference) -> np.ndarray:
    """Unit component of ``vector`` perpendicular to unit ``reference``."""
    vector = np.asarray(vector, dtype=np.float64)
    return _unit(vector - (vector @ reference) * reference)


# -- template data --------------------------------------------------------------------------
@lru_cache(maxsize=4)
def _load_template(resolution: str):
    path = _DATA_FOLDER / f"mesh_{resolution}.npz"
    try:
        landmarks = json.loads((_DATA_FOLDER / "template.json").read_text())["landmarks"]
        with np.load(path) as data:
            vertices = data["vertices"].astype(np.float64)
            faces = data["faces"].astype(np.int64)
            weights = data["segment_weights"].astype(np.float64)
    except (OSError, KeyError, ValueError) as exc:
        raise FileFormatError(path, f"cannot read the body template: {exc}") from None
    weights /= weights.sum(1, keepdims=True)
    landmarks = {name: np.asarray(point, dtype=np.float64) for name, point in landmarks.items()}
    return landmarks, vertices, faces, weights


def _shape_body(landmarks, vertices, weights, shape: BodyShape):
    """Apply ``shape`` to the template: new landmarks and vertices (see :class:`BodyShape`)."""
    new_landmarks = dict(landmarks)
    affine = {}
    # Parents first: every segment's pivot is carried by an earlier segment.
    for name in SEGMENT_NAMES:
        pivot, distal, carried = _SEGMENT_GEOMETRY[name]
        axis = np.array([0.0, 0.0, 1.0]) if distal is None else _unit(landmarks[distal] - landmarks[pivot])
        length = shape.scale_of(name, "length_scales")
        girth = shape.scale_of(name, "girth_scales")
        # M_k = length u u^T + girth (I - u u^T), about the (moved) pivot.
        matrix = length * np.outer(axis, axis) + girth * (np.eye(3) - np.outer(axis, axis))
        origin_old, origin_new = landmarks[pivot], new_landmarks[pivot]
        affine[name] = (matrix, origin_old, origin_new)
        for landmark in carried:
            new_landmarks[landmark] = origin_new + matrix @ (landmarks[landmark] - origin_old)
    moved = np.zeros_like(vertices)
    for k, name in enumerate(SEGMENT_NAMES):
        matrix, origin_old, origin_new = affine[name]
        moved += weights[:, k : k + 1] * (origin_new + (vertices - origin_old) @ matrix.T)
    if shape.height is not None:
        factor = shape.height / (moved[:, 2].max() - moved[:, 2].min())
        moved = moved * factor
        new_landmarks = {name: point * factor for name, point in new_landmarks.items()}
    return new_landmarks, moved


def _flexion_angle(proximal, distal, axis) -> float:
    """Signed rotation about ``axis`` taking direction ``proximal`` to ``distal``."""
    a = _perpendicular(proximal, axis)
    b = _perpendicular(distal, axis)
    return float(np.arctan2(np.cross(a, b) @ axis, a @ b))


def _skeleton(landmarks) -> KinematicTree:
    """Joints and segments of the body from landmark positions (model frame)."""
    forward = np.array([0.0, -1.0, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    joints: list[Joint] = []
    index = {}

    def add(name, parent, axis, point, limits):
        index[name] = len(joints)
        joints.append(
            Joint(
                name, -1 if parent is None else index[parent], _unit(axis), np.array(point, dtype=np.float64), *limits
            )
        )
        return name

    def ball(prefix, parent, axes, point, kinds, limit_keys):
        last = parent
        for axis, kind, key in zip(axes, kinds, limit_keys):
            last = add(f"{prefix}_{kind}", last, axis, point, _LIMITS[key])
        return last

    lateral = np.array([1.0, 0.0, 0.0])
    # Spine and neck: flex about +x (top goes forward), bend about +y (to the left), twist about +z.
    spine = ball(
        "spine",
        None,
        (lateral, np.array([0.0, 1.0, 0.0]), up),
        landmarks["spine"],
        _BALL,
        ("spine_flex", "spine_bend", "spine_twist"),
    )
    ball(
        "neck",
        spine,
        (lateral, np.array([0.0, 1.0, 0.0]), up),
        landmarks["neck"],
        _BALL,
        ("neck_flex", "neck_bend", "neck_twist"),
    )
    for side, sign in (("l", 1.0), ("r", -1.0)):
        outward = sign * lateral
        # Shoulder: omega x d = motion direction; flex moves the arm forward, abd outward/up.
        d = _unit(landmarks[f"{side}_elbow"] - landmarks[f"{side}_shoulder"])
        flex = _unit(np.cross(d, _perpendicular(forward, d)))
        abd = _unit(np.cross(d, _perpendicular(outward, d)))
        abd = _perpendicular(abd, flex)
        twist = sign * d  # internal rotation: the forward-pointing forearm turns medially
        shoulder = ball(
            f"{side}_shoulder",
            spine,
            (flex, abd, twist),
            landmarks[f"{side}_shoulder"],
            _SHOULDER,
            ("shoulder_flex", "shoulder_abd", "shoulder_twist"),
        )
        forearm = landmarks[f"{side}_wrist"] - landmarks[f"{side}_elbow"]
        elbow_axis = np.cross(d, forearm)
        if np.linalg.norm(elbow_axis) < 0.05 * np.linalg.norm(forearm):  # straight arm: bend forward
            elbow_axis = np.cross(d, _perpendicular(forward, d))
        elbow_axis = _unit(elbow_axis)
        rest = _flexion_angle(d, forearm, elbow_axis)
        add(f"{side}_elbow", shoulder, elbow_axis, landmarks[f"{side}_elbow"], (-rest, _ELBOW_MAX_FLEXION - rest))
    backward = -forward
    for side, sign in (("l", 1.0), ("r", -1.0)):
        outward = sign * lateral
        d = _unit(landmarks[f"{side}_knee"] - landmarks[f"{side}_hip"])
        flex = _unit(np.cross(d, _perpendicular(forward, d)))
        abd = _perpendicular(np.cross(d, _perpendicular(outward, d)), flex)
        twist = sign * d
        hip = ball(
            f"{side}_hip",
            None,
            (flex, abd, twist),
            landmarks[f"{side}_hip"],
            _HIP,
            ("hip_flex", "hip_abd", "hip_twist"),
        )
        shin = landmarks[f"{side}_ankle"] - landmarks[f"{side}_knee"]
        knee_axis = _unit(np.cross(shin, _perpendicular(backward, _unit(shin))))
        rest = _flexion_angle(d, shin, knee_axis)
        knee = add(
            f"{side}_knee", hip, knee_axis, landmarks[f"{side}_knee"], (-max(rest, 0.0), _KNEE_MAX_FLEXION - rest)
        )
        # Ankle: plantarflexion about the knee's lateral axis (toes down), inversion about the foot.
        toe_forward = _perpendicular(landmarks[f"{side}_toe"] - landmarks[f"{side}_ankle"], up)
        ankle_flex_axis = _unit(np.cross(toe_forward, -up))  # omega x forward = down
        flex_name = add(f"{side}_ankle_flex", knee, ankle_flex_axis, landmarks[f"{side}_ankle"], _LIMITS["ankle_flex"])
        inversion_axis = -sign * toe_forward  # sole turns medially
        add(f"{side}_ankle_inv", flex_name, inversion_axis, landmarks[f"{side}_ankle"], _LIMITS["ankle_inv"])
    segment_joint = {
        "pelvis": None,
        "torso": "spine_twist",
        "head": "neck_twist",
        "l_upper_arm": "l_shoulder_twist",
        "l_forearm": "l_elbow",
        "r_upper_arm": "r_shoulder_twist",
        "r_forearm": "r_elbow",
        "l_thigh": "l_hip_twist",
        "l_shin": "l_knee",
        "l_foot": "l_ankle_inv",
        "r_thigh": "r_hip_twist",
        "r_shin": "r_knee",
        "r_foot": "r_ankle_inv",
    }
    segments = [
        Segment(name, -1 if segment_joint[name] is None else index[segment_joint[name]]) for name in SEGMENT_NAMES
    ]
    order = [j.name for j in joints]
    if tuple(order) != BODY_JOINTS:
        raise ModelError(f"expected the joint order {BODY_JOINTS}, got {tuple(order)}")
    return KinematicTree(joints, segments)


_SEGMENT_COLORS = {
    "pelvis": (40, 50, 90),
    "torso": (170, 40, 40),
    "head": (225, 180, 150),
    "upper_arm": (170, 40, 40),
    "forearm": (225, 180, 150),
    "thigh": (40, 50, 90),
    "shin": (40, 50, 90),
    "foot": (60, 60, 60),
}


def _vertex_colors(labels, vertices, seed: int = 0) -> np.ndarray:
    """Clothing-like colours per segment with seeded blotches (texture for the motion cues)."""
    rng = np.random.default_rng(seed)
    base = np.array([_SEGMENT_COLORS[n[2:] if n[:2] in ("l_", "r_") else n] for n in SEGMENT_NAMES], float)
    colors = base[labels]
    # A smooth random field: the mean of a few plane waves of 12 cm wavelength.
    directions = rng.normal(size=(12, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    phases = rng.uniform(0, 2 * np.pi, 12)
    field_value = np.sin(vertices @ directions.T * (2 * np.pi / 0.12) + phases).mean(1)
    field_value = np.clip(field_value / field_value.std(), -2.0, 2.0)[:, None] / 2.0  # in [-1, 1]
    colors = colors * (1.0 + 0.5 * field_value) + 45.0 * field_value
    return np.clip(colors, 0, 255).astype(np.uint8)


def build_body_model(
    shape: BodyShape = BodyShape(), resolution: str = "medium", *, colors: bool = True, name: str = "body"
) -> Model:
    """Build the articulated human body model (26 joint angles + 6 global DOF).

    Parameters
    ----------
    shape : BodyShape
        Height and segment proportions of the subject; the default is the template body
        (1.666 m).
    resolution : {"low", "medium", "high"}
        Skin resolution: 615, 1229 (default, for tracking) or 12272 vertices.
    colors : bool
        Give the skin clothing-like vertex colours with a seeded blotch pattern, so that optical
        flow and SIFT find texture on it. Without, ``vertex_colors`` is None.
    name : str
        The model's name.

    Returns
    -------
    Model
        Rest pose in the A-pose; model frame z up, facing -y, origin at the hip centre (module
        docstring). ``tree`` has the joints ``BODY_JOINTS`` and segments ``SEGMENT_NAMES``.
    """
    if resolution not in RESOLUTIONS:
        raise InputError(f"expected a resolution in {tuple(RESOLUTIONS)} for `resolution`, got `{resolution}`")
    if not isinstance(shape, BodyShape):
        raise InputError(f"expected a BodyShape for `shape`, got {type(shape).__name__}")
    landmarks, vertices, faces, weights = _load_template(resolution)
    landmarks, vertices = _shape_body(landmarks, vertices, weights, shape)
    tree = _skeleton(landmarks)
    labels = np.argmax(weights, axis=1)
    return Model(
        vertices,
        faces.copy(),
        tree,
        labels,
        vertex_colors=_vertex_colors(labels, vertices) if colors else None,
        name=name,
    )


def body_info(model: Model) -> BodyInfo:
    """Landmarks, limb directions and rest-pose measurements of a :func:`build_body_model` model."""
    tree = model.tree
    if tuple(tree.joint_names) != BODY_JOINTS or tuple(s.name for s in tree.segments) != SEGMENT_NAMES:
        raise InputError("expected a model from `build_body_model` for `model`, got other joints or segments")
    joint = {j.name: j for j in tree.joints}
    point = {name: np.asarray(j.point, dtype=np.float64) for name, j in joint.items()}
    v, labels = model.vertices, model.vertex_segments
    landmarks = {
        "hip_center": 0.5 * (point["l_hip_flex"] + point["r_hip_flex"]),
        "spine": point["spine_flex"],
        "neck": point["neck_flex"],
    }
    head = labels == SEGMENT_NAMES.index("head")
    landmarks["head_top"] = v[head][np.argmax(v[head, 2])]
    directions = {"pelvis": np.array([0.0, 0.0, 1.0]), "torso": _unit(point["neck_flex"] - point["spine_flex"])}
    directions["head"] = _unit(landmarks["head_top"] - point["neck_flex"])
    elbow_rest, knee_rest = [], []
    for side, sign in (("l", 1.0), ("r", -1.0)):
        landmarks[f"{side}_shoulder"] = point[f"{side}_shoulder_flex"]
        landmarks[f"{side}_elbow"] = point[f"{side}_elbow"]
        landmarks[f"{side}_hip"] = point[f"{side}_hip_flex"]
        landmarks[f"{side}_knee"] = point[f"{side}_knee"]
        landmarks[f"{side}_ankle"] = point[f"{side}_ankle_flex"]
        upper_arm = _unit(point[f"{side}_elbow"] - point[f"{side}_shoulder_flex"])
        rest = -float(joint[f"{side}_elbow"].lower)
        elbow_rest.append(rest)
        # The forearm is the upper arm turned by the rest flexion about the elbow axis.
        axis = _unit(joint[f"{side}_elbow"].axis)
        forearm = upper_arm * np.cos(rest) + np.cross(axis, upper_arm) * np.sin(rest)
        knee_rest.append(_KNEE_MAX_FLEXION - float(joint[f"{side}_knee"].upper))
        directions.update(
            {
                f"{side}_upper_arm": upper_arm,
                f"{side}_forearm": _unit(forearm),
                f"{side}_thigh": _unit(point[f"{side}_knee"] - point[f"{side}_hip_flex"]),
                f"{side}_shin": _unit(point[f"{side}_ankle_flex"] - point[f"{side}_knee"]),
                # Horizontal toe direction: the inversion axis is -sign * toe direction.
                f"{side}_foot": _unit(-sign * np.asarray(joint[f"{side}_ankle_inv"].axis, dtype=np.float64)),
            }
        )
        for key, segment, base in (
            (f"{side}_hand_tip", f"{side}_forearm", f"{side}_elbow"),
            (f"{side}_toe_tip", f"{side}_foot", f"{side}_ankle"),
        ):
            candidates = v[labels == SEGMENT_NAMES.index(segment)]
            landmarks[key] = candidates[np.argmax(np.linalg.norm(candidates - landmarks[base], axis=1))]
    sole = float(v[:, 2].min())
    return BodyInfo(
        landmarks={k: np.asarray(p, dtype=np.float64) for k, p in landmarks.items()},
        bone_directions=directions,
        pelvis_height=float(landmarks["hip_center"][2] - sole),
        height=float(v[:, 2].max() - sole),
        elbow_rest_flexion=float(np.mean(elbow_rest)),
        knee_rest_flexion=float(np.mean(knee_rest)),
    )


def upper_body_joints() -> tuple[str, ...]:
    """Joints of the upper-body model (spine, neck, shoulders, elbows): 14 angles.

    For the paper's upper-body (arm waving) sequence the leg joints are frozen at zero; pass
    these names to :func:`joint_indices` to get the free subset.
    """
    return tuple(
        n for n in BODY_JOINTS if n.startswith(("spine", "neck", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow"))
    )


def lower_body_joints() -> tuple[str, ...]:
    """Joints of the legs (hips, knees, ankles): 12 angles."""
    upper = set(upper_body_joints())
    return tuple(n for n in BODY_JOINTS if n not in upper)


def joint_indices(model: Model, names) -> np.ndarray:
    """(k,) int indices of the joints ``names`` in ``model.tree``."""
    return np.array([model.tree.joint_index(n) for n in names], dtype=np.int64)


# -- deriving the shipped template from the MakeHuman assets -------------------------------
def _read_makehuman_obj(path: Path):
    vertices, groups, current = [], {}, None
    with open(path) as handle:
        for line in handle:
            if line.startswith("v "):
                vertices.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("g "):
                current = line.split()[1]
            elif line.startswith("f "):
                groups.setdefault(current, []).extend(int(t.split("/")[0]) - 1 for t in line.split()[1:])
    return np.asarray(vertices), {g: np.unique(ix) for g, ix in groups.items()}


def derive_body_data(source_folder, output_folder) -> list[Path]:
    """Derive the shipped body template from the MakeHuman/Anny assets.

    Reads ``base.obj`` (MakeHuman hm08 base mesh, decimetres, y up), ``rig.default.json`` and
    ``weights.default.json`` (CC0) and the Anny body-only topologies ``anny_notoes*.obj``
    (Apache-2.0, metres, same frame). Writes ``template.json`` (rig landmarks in the model frame)
    and ``mesh_{low,medium,high}.npz`` (vertices, faces, per-vertex segment weights).

    Model frame: (x, y, z)_model = (x, -z, y)_source - hip centre, i.e. z up, facing -y.
    Each vertex's segment weights are the MakeHuman skinning weights summed over the bones of
    each segment (``_BONE_SEGMENTS``, other bones inherit their parent's segment); decimated
    meshes take the weights of the nearest full-resolution vertex.
    """
    import trimesh
    from scipy.spatial import cKDTree

    source, output = Path(source_folder), Path(output_folder)
    output.mkdir(parents=True, exist_ok=True)
    base_vertices, groups = _read_makehuman_obj(source / "base.obj")
    base_vertices = base_vertices * 0.1  # decimetres -> metres
    rig = json.loads((source / "rig.default.json").read_text())
    bone_weights = json.loads((source / "weights.default.json").read_text())["weights"]

    def to_model(points):
        points = np.asarray(points, dtype=np.float64)
        return np.stack([points[..., 0], -points[..., 2], points[..., 1]], axis=-1)

    cube_centroids = {g: base_vertices[ix].mean(0) for g, ix in groups.items() if g.startswith("joint-")}
    landmarks = {
        name: to_model(np.mean([cube_centroids[c] for c in cubes], axis=0)) for name, cubes in _LANDMARK_CUBES.items()
    }
    origin = landmarks["hip_center"].copy()
    landmarks = {name: p - origin for name, p in landmarks.items()}

    def segment_of(bone):
        while bone not in _BONE_SEGMENTS:
            parent = rig[bone].get("parent")
            if not parent:
                raise ModelError(f"expected bone `{bone}` to descend from a mapped bone")
            bone = parent
        return _BONE_SEGMENTS[bone]

    segment_weights = np.zeros((base_vertices.shape[0], len(SEGMENT_NAMES)))
    for bone, pairs in bone_weights.items():
        if not pairs:
            continue
        k = SEGMENT_NAMES.index(segment_of(bone))
        pairs = np.asarray(pairs, dtype=np.float64)
        np.add.at(segment_weights[:, k], pairs[:, 0].astype(np.int64), pairs[:, 1])
    full = trimesh.load(source / "anny_notoes.obj", process=False, force="mesh")
    full_vertices = np.asarray(full.vertices, dtype=np.float64)
    distance, base_index = cKDTree(base_vertices[groups["body"]]).query(full_vertices)
    if distance.max() > 1e-6:
        raise ModelError(
            f"expected the Anny topology on the MakeHuman body vertices, got offsets up to {distance.max()} m"
        )
    full_weights = segment_weights[groups["body"][base_index]]
    if np.any(full_weights.sum(1) <= 0):
        raise ModelError("expected every body vertex to carry skinning weight")
    full_weights /= full_weights.sum(1, keepdims=True)
    written = []
    for resolution, filename in (
        ("high", "anny_notoes.obj"),
        ("medium", "anny_notoes_collapse10pc.obj"),
        ("low", "anny_notoes_collapse5pc.obj"),
    ):
        mesh = trimesh.load(source / filename, process=False, force="mesh")
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        if not trimesh.Trimesh(vertices, mesh.faces, process=False).is_watertight:
            raise ModelError(f"expected a watertight mesh in `{filename}`")
        _, nearest = cKDTree(full_vertices).query(vertices)
        weights = full_weights[nearest]
        path = output / f"mesh_{resolution}.npz"
        np.savez_compressed(
            path,
            vertices=(to_model(vertices) - origin).astype(np.float32),
            faces=np.asarray(mesh.faces, dtype=np.int32),
            segment_weights=np.round(weights * 255).astype(np.uint8),
        )
        written.append(path)
    path = output / "template.json"
    path.write_text(
        json.dumps(
            {
                "frame": "metres; z up, body faces -y, left side +x, origin at the hip centre",
                "segments": list(SEGMENT_NAMES),
                "landmarks": {name: np.round(p, 6).tolist() for name, p in landmarks.items()},
            },
            indent=1,
        )
    )
    written.append(path)
    return written
