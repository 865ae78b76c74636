"""Objects for synthetic sequences: analogues of the objects in the paper's Section VI.

- :func:`tea_box` — a box with a procedurally "printed" texture (text-like strokes, stripes,
  logos from random shapes), rich in SIFT features (paper Fig. 5).
- :func:`puncher` — a poorly textured, homogeneously coloured office puncher (Fig. 7).
- :func:`teapot` — the Newell teapot scaled to metres, plain or with a procedural pattern (Fig. 10).
- :func:`toy_car` — a procedural toy car from boxes and cylinders (Fig. 11; the paper used a
  real toy car — no free textured car mesh small enough to ship was available).
- :func:`spot_cow` — Keenan Crane's textured cow (public domain), moderately textured (Table I).
- :func:`occluder_box` — plain or textured boxes used as moving occluders (Figs. 12–13).
- :func:`mesh_object` — any mesh file, for sequences of the user's own objects.

All models are in metres, z up, with the origin at the centre of the bounding box, and have
faces counter-clockwise seen from outside. Randomness is drawn from a seeded generator only.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from cuetrack.errors import InputError
from cuetrack.model.mesh import Model, load_mesh

DATA_DIR = Path(__file__).resolve().parent.parent / "data"

# The six faces of a unit box as (normal axis, sign, in-plane u axis, in-plane v axis), u x v = n.
_BOX_FACES = (
    (np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])),  # +x
    (np.array([-1.0, 0, 0]), np.array([0, -1.0, 0]), np.array([0, 0, 1.0])),  # -x
    (np.array([0, 1.0, 0]), np.array([-1.0, 0, 0]), np.array([0, 0, 1.0])),  # +y
    (np.array([0, -1.0, 0]), np.array([1.0, 0, 0]), np.array([0, 0, 1.0])),  # -y
    (np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0])),  # +z (top)
    (np.array([0, 0, -1.0]), np.array([1.0, 0, 0]), np.array([0, -1.0, 0])),  # -z (bottom)
)


def _rng(seed) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


# -- mesh primitives ----------------------------------------------------------------------
def box_mesh(size, subdivisions: int = 4, atlas: tuple[int, int] = (3, 2)):
    """A box centred at the origin, each face a grid of ``subdivisions`` x ``subdivisions`` quads.

    Parameters
    ----------
    size : (3,) float
        Edge lengths along x, y, z, metres.
    subdivisions : int
        Quads per face edge (more vertices help vertex-based cues).
    atlas : (columns, rows)
        Each face maps to one cell of a texture atlas (faces +x, -x, +y, -y, +z, -z in
        row-major cell order).

    Returns
    -------
    vertices : (V, 3) float
    faces : (F, 3) int
    uv : (V, 2) float
        Texture coordinates in [0, 1], v up.
    """
    size = np.asarray(size, dtype=np.float64)
    if size.shape != (3,) or np.any(size <= 0):
        raise InputError(f"expected 3 positive edge lengths for `size`, got {size.tolist()}")
    n = int(subdivisions)
    if n < 1:
        raise InputError(f"expected subdivisions >= 1 for `subdivisions`, got {subdivisions}")
    columns, rows = atlas
    s = np.linspace(0.0, 1.0, n + 1)
    grid_u, grid_v = np.meshgrid(s, s, indexing="xy")  # (n+1, n+1): [row j, column i]
    vertices, faces, uv = [], [], []
    offset = 0
    for index, (normal, u_axis, v_axis) in enumerate(_BOX_FACES):
        half = 0.5 * size
        center = normal * half
        extent_u = np.abs(u_axis) @ size
        extent_v = np.abs(v_axis) @ size
        points = (
            center
            + ((grid_u.ravel() - 0.5) * extent_u)[:, None] * u_axis
            + ((grid_v.ravel() - 0.5) * extent_v)[:, None] * v_axis
        )
        vertices.append(points)
        cell_column, cell_row = index % columns, index // columns
        # Small inset so bilinear lookups stay inside the cell.
        inset = 0.004
        cu = (cell_column + inset + grid_u.ravel() * (1 - 2 * inset)) / columns
        cv = 1.0 - (cell_row + inset + (1.0 - grid_v.ravel()) * (1 - 2 * inset)) / rows
        uv.append(np.stack([cu, cv], axis=1))
        j, i = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        a = (j * (n + 1) + i).ravel() + offset
        b, c, d = a + 1, a + n + 2, a + n + 1
        faces.append(np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]))
        offset += points.shape[0]
    return np.concatenate(vertices), np.concatenate(faces), np.concatenate(uv)


def cylinder_mesh(radius: float, length: float, segments: int = 24, axis: int = 2):
    """A closed cylinder centred at the origin along coordinate ``axis``.

    Returns
    -------
    vertices : (V, 3) float
    faces : (F, 3) int
    """
    angles = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=1)
    bottom = np.concatenate([ring, np.full((segments, 1), -0.5 * length)], axis=1)
    top = np.concatenate([ring, np.full((segments, 1), 0.5 * length)], axis=1)
    centers = np.array([[0, 0, -0.5 * length], [0, 0, 0.5 * length]])
    vertices = np.concatenate([bottom, top, centers])
    k = np.arange(segments)
    k1 = (k + 1) % segments
    side = np.concatenate(
        [np.stack([k, k1, k1 + segments], 1), np.stack([k, k1 + segments, k + segments], 1)]
    )
    cap_bottom = np.stack([np.full(segments, 2 * segments), k1, k], 1)
    cap_top = np.stack([np.full(segments, 2 * segments + 1), k + segments, k1 + segments], 1)
    faces = np.concatenate([side, cap_bottom, cap_top])
    # Cyclic permutations of the axes keep the faces' orientation.
    if axis == 0:
        vertices = vertices[:, [2, 0, 1]]
    elif axis == 1:
        vertices = vertices[:, [1, 2, 0]]
    return vertices, faces


def _merge(parts):
    """Concatenate ``(vertices, faces, color)`` parts into one mesh with per-vertex colours."""
    vertices, faces, colors = [], [], []
    offset = 0
    for v, f, color in parts:
        vertices.append(v)
        faces.append(f + offset)
        colors.append(np.tile(np.asarray(color, dtype=np.uint8), (v.shape[0], 1)))
        offset += v.shape[0]
    return np.concatenate(vertices), np.concatenate(faces), np.concatenate(colors)


def _centered(vertices: np.ndarray) -> np.ndarray:
    return vertices - 0.5 * (vertices.min(0) + vertices.max(0))


# -- procedural textures ------------------------------------------------------------------
def printed_texture(width: int, height: int, seed=0, *, density: float = 1.0) -> np.ndarray:
    """A packaging-like texture: colour bands, stripes, text-like strokes and shape logos.

    Parameters
    ----------
    width, height : int
        Texture size in pixels.
    seed : int or numpy Generator
    density : float
        Scales the number of strokes and shapes (1.0: richly textured, ~0.3: moderate).

    Returns
    -------
    (height, width, 3) uint8 RGB
    """
    rng = _rng(seed)
    base = rng.integers(40, 230, size=3)
    image = np.empty((height, width, 3), np.uint8)
    image[:] = base
    # Colour bands and stripes.
    for _ in range(int(rng.integers(2, 5))):
        y0 = int(rng.integers(0, height))
        h = int(rng.integers(height // 20 + 1, height // 4 + 2))
        cv2.rectangle(
            image, (0, y0), (width, y0 + h), tuple(int(c) for c in rng.integers(0, 256, 3)), -1
        )
    for _ in range(int(rng.integers(3, 9) * density)):
        x0 = int(rng.integers(0, width))
        w = int(rng.integers(2, max(3, width // 30)))
        cv2.rectangle(
            image, (x0, 0), (x0 + w, height), tuple(int(c) for c in rng.integers(0, 256, 3)), -1
        )
    # Logos from random shapes.
    for _ in range(int(rng.integers(3, 7) * density) + 1):
        color = tuple(int(c) for c in rng.integers(0, 256, 3))
        cx, cy = int(rng.integers(0, width)), int(rng.integers(0, height))
        r = int(rng.integers(max(3, min(width, height) // 25), max(4, min(width, height) // 7)))
        kind = int(rng.integers(0, 3))
        if kind == 0:
            cv2.circle(image, (cx, cy), r, color, -1, cv2.LINE_AA)
        elif kind == 1:
            pts = rng.normal(0, r, size=(int(rng.integers(3, 7)), 2)) + (cx, cy)
            cv2.fillPoly(image, [pts.astype(np.int32)], color, cv2.LINE_AA)
        else:
            cv2.ellipse(
                image,
                (cx, cy),
                (r, max(2, r // 2)),
                float(rng.uniform(0, 180)),
                0,
                360,
                color,
                -1,
                cv2.LINE_AA,
            )
    # Text-like strokes: lines of random letters.
    letters = np.array(list("ABCDEFGHKLMNPRSTUVWXYZ0123456789abdeghkmnpqrsuvwxyz"))
    fonts = (
        cv2.FONT_HERSHEY_SIMPLEX,
        cv2.FONT_HERSHEY_DUPLEX,
        cv2.FONT_HERSHEY_COMPLEX,
        cv2.FONT_HERSHEY_TRIPLEX,
    )
    for _ in range(int(rng.integers(6, 14) * density) + 1):
        text = "".join(rng.choice(letters, size=int(rng.integers(3, 10))))
        scale = float(rng.uniform(0.3, 1.4)) * min(width, height) / 256
        thickness = int(rng.integers(1, 3))
        org = (int(rng.integers(-width // 8, width)), int(rng.integers(10, height + 10)))
        dark = rng.random() < 0.6
        color = tuple(
            int(c) for c in (rng.integers(0, 70, 3) if dark else rng.integers(190, 256, 3))
        )
        cv2.putText(
            image,
            text,
            org,
            fonts[int(rng.integers(0, len(fonts)))],
            scale,
            color,
            thickness,
            cv2.LINE_AA,
        )
    return image


# -- objects ------------------------------------------------------------------------------
def tea_box(
    seed=0, *, size=(0.16, 0.08, 0.11), subdivisions: int = 6, texture_size: int = 256
) -> Model:
    """A textured tea box (paper Fig. 5): a box with a printed-like procedural texture.

    Parameters
    ----------
    seed : int
        Texture seed.
    size : (3,) float
        Edge lengths (x, y, z), metres.
    subdivisions : int
        Quads per face edge.
    texture_size : int
        Pixel size of one face's cell in the 3 x 2 texture atlas.
    """
    rng = _rng(seed)
    vertices, faces, uv = box_mesh(size, subdivisions)
    cell = int(texture_size)
    texture = np.concatenate(
        [
            np.concatenate([printed_texture(cell, cell, rng) for _ in range(3)], axis=1)
            for _ in range(2)
        ],
        axis=0,
    )
    return Model(vertices, faces, uv=uv, texture=texture, name="tea_box")


def puncher(*, color=(70, 80, 150), subdivisions: int = 4) -> Model:
    """A poorly textured office puncher (paper Fig. 7): homogeneous colour, mild shading only.

    Base plate, body and a slanted lever, 0.14 x 0.07 x 0.07 m overall.
    """
    parts = []
    v, f, _ = box_mesh((0.14, 0.07, 0.012), subdivisions)
    parts.append((v + [0, 0, 0.006], f, color))
    v, f, _ = box_mesh((0.09, 0.06, 0.035), subdivisions)
    parts.append((v + [-0.02, 0, 0.012 + 0.0175], f, color))
    v, f, _ = box_mesh((0.12, 0.05, 0.014), subdivisions)
    angle = np.radians(-10.0)
    rot = np.array(
        [[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]]
    )
    parts.append((v @ rot.T + [0.0, 0, 0.06], f, tuple(int(0.9 * c) for c in color)))
    vertices, faces, colors = _merge(parts)
    return Model(_centered(vertices), faces, vertex_colors=colors, name="puncher")


def toy_car(seed=0, *, body_color=None) -> Model:
    """A procedural toy car (paper Fig. 11): body and cabin boxes, four wheel cylinders.

    About 0.16 x 0.08 x 0.07 m; colours per part so the contour and some interior edges are visible.
    """
    rng = _rng(seed)
    body_color = tuple(
        int(c) for c in (rng.integers(120, 230, 3) if body_color is None else body_color)
    )
    parts = []
    v, f, _ = box_mesh((0.16, 0.075, 0.03), 6)
    parts.append((v + [0, 0, 0.03], f, body_color))
    v, f, _ = box_mesh((0.08, 0.065, 0.028), 4)
    parts.append((v + [-0.01, 0, 0.059], f, tuple(int(0.55 * c) + 40 for c in body_color)))
    v, f, _ = box_mesh((0.012, 0.07, 0.01), 2)
    parts.append((v + [0.078, 0, 0.028], f, (230, 230, 60)))  # headlights bar
    # Windows, side stripes and a rear bar: thin parts standing 1 mm proud of the surfaces.
    stripe_color = tuple(int(c) for c in (255 - np.asarray(body_color)) // 2 + 40)
    for side in (-1, 1):
        v, f, _ = box_mesh((0.028, 0.002, 0.017), 1)
        for x in (-0.027, 0.007):
            parts.append((v + [x, side * 0.0335, 0.06], f, (40, 50, 70)))
        v, f, _ = box_mesh((0.15, 0.002, 0.006), 2)
        parts.append((v + [0, side * 0.0385, 0.032], f, stripe_color))
    v, f, _ = box_mesh((0.002, 0.055, 0.018), 1)
    parts.append((v + [0.031, 0, 0.06], f, (40, 50, 70)))  # windscreen
    parts.append((v + [-0.051, 0, 0.06], f, (40, 50, 70)))  # rear window
    v, f, _ = box_mesh((0.004, 0.07, 0.008), 1)
    parts.append((v + [-0.081, 0, 0.026], f, (180, 30, 30)))  # rear lights
    for x in (-0.05, 0.05):
        for y in (-0.04, 0.04):
            v, f = cylinder_mesh(0.016, 0.014, 20, axis=1)
            parts.append((v + [x, y, 0.016], f, (30, 30, 30)))
            v, f = cylinder_mesh(0.008, 0.0145, 12, axis=1)
            parts.append((v + [x, y, 0.016], f, (200, 200, 200)))
    vertices, faces, colors = _merge(parts)
    return Model(_centered(vertices), faces, vertex_colors=colors, name="toy_car")


def occluder_box(size=(0.05, 0.05, 0.25), *, color=None, textured: bool = False, seed=0) -> Model:
    """A box used as a moving occluder (paper Figs. 12–13)."""
    rng = _rng(seed)
    vertices, faces, uv = box_mesh(size, 2)
    if textured:
        cell = 128
        texture = np.concatenate(
            [
                np.concatenate([printed_texture(cell, cell, rng, density=0.5) for _ in range(3)], 1)
                for _ in range(2)
            ],
            0,
        )
        return Model(vertices, faces, uv=uv, texture=texture, name="occluder")
    color = tuple(int(c) for c in (rng.integers(60, 220, 3) if color is None else color))
    return Model(
        vertices,
        faces,
        vertex_colors=np.tile(np.asarray(color, np.uint8), (vertices.shape[0], 1)),
        name="occluder",
    )


_Y_UP_TO_Z_UP = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])


def teapot(*, width: float = 0.15, pattern: bool = True, seed=0, color=(225, 220, 205)) -> Model:
    """The Newell teapot (shipped with the package), ``width`` metres along its spout axis (x).

    Parameters
    ----------
    width : float
        Extent along x after scaling, metres (default 0.15).
    pattern : bool
        True: a procedural decoration mapped cylindrically (some texture for the motion cues,
        like the paper's decorated teapot); False: plain ``color``.
    """
    model = load_mesh(DATA_DIR / "teapot" / "teapot.obj", name="teapot")
    v = model.vertices @ _Y_UP_TO_Z_UP.T
    v = _centered(v) * (width / np.ptp(v[:, 0]))
    if not pattern:
        colors = np.tile(np.asarray(color, np.uint8), (v.shape[0], 1))
        return Model(v, model.faces, vertex_colors=colors, name="teapot")
    rng = _rng(seed)
    texture = printed_texture(512, 256, rng, density=0.5)
    texture = (0.5 * texture + 0.5 * np.asarray(color)).astype(np.uint8)
    # Cylindrical mapping about z; the seam lies behind the handle.
    u = (np.arctan2(v[:, 1], v[:, 0]) / (2 * np.pi) + 0.5) % 1.0
    height = (v[:, 2] - v[:, 2].min()) / np.ptp(v[:, 2])
    uv = np.stack([u, height], axis=1)
    return Model(v, model.faces, uv=uv, texture=texture, name="teapot")


def spot_cow(*, length: float = 0.16) -> Model:
    """Keenan Crane's Spot, textured (shipped with the package): ``length`` metres nose to tail.

    Moderately textured (large patches), used for the stereo noise experiment (paper Table I).
    """
    model = load_mesh(DATA_DIR / "spot" / "spot.obj", name="spot")
    v = model.vertices @ _Y_UP_TO_Z_UP.T
    v = _centered(v)
    v *= length / np.ptp(v, axis=0).max()
    return Model(v, model.faces, uv=model.uv, texture=model.texture, name="spot")


OBJECTS = {
    "tea_box": tea_box,
    "puncher": lambda seed=0: puncher(),
    "teapot": lambda seed=0: teapot(seed=seed),
    "teapot_plain": lambda seed=0: teapot(pattern=False),
    "toy_car": toy_car,
    "spot": lambda seed=0: spot_cow(),
}


MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")
"""File endings :func:`make_object` reads as a mesh of the user's own object."""


def _is_mesh_file_name(name) -> bool:
    return str(name).lower().endswith(MESH_SUFFIXES)


def mesh_object(path, *, size: float = 0.15) -> Model:
    """An object from a mesh file (any format :func:`~cuetrack.model.mesh.load_mesh` reads, with
    its texture or vertex colours): centred on its bounding box and scaled so that its longest
    side is ``size`` metres, axes as in the file (glTF's y up turned to z up). For synthetic
    sequences of objects other than the shipped ones."""
    if not np.isfinite(size) or size <= 0:
        raise InputError(f"expected a positive size in metres for `size`, got {size!r}")
    path = Path(path)
    model = load_mesh(path, name=path.stem)
    vertices = model.vertices
    if path.suffix.lower() in (".glb", ".gltf"):
        vertices = vertices @ _Y_UP_TO_Z_UP.T  # glTF is y up
    extent = float(np.ptp(vertices, axis=0).max())
    if extent <= 0:
        raise InputError(f"expected a mesh with a non-zero extent in {path}, got all vertices at one point")
    vertices = _centered(vertices) * (size / extent)
    return Model(
        vertices, model.faces, uv=model.uv, texture=model.texture, vertex_colors=model.vertex_colors,
        name=path.stem,
    )


def check_object_name(name) -> bool:
    """Whether ``name`` is a mesh file (True) or a shipped object (False); raises
    :class:`~cuetrack.errors.InputError` for neither."""
    if _is_mesh_file_name(name):
        if not Path(name).is_file():
            raise InputError(f"expected a mesh file for the object, got `{name}` (no such file)")
        return True
    if name not in OBJECTS:
        raise InputError(f"expected an object name in {sorted(OBJECTS)} or a mesh file, got `{name}`")
    return False


def object_label(name) -> str:
    """How tables name an object: a mesh file by its file name without the ending."""
    return Path(name).stem if _is_mesh_file_name(name) else str(name)


def object_labels(names) -> list[str]:
    """:func:`object_label` of each name, mesh files of the same name told apart by their
    folder (``011_banana/textured``, ``035_drill/textured``)."""
    plain = [object_label(name) for name in names]
    return [
        f"{Path(name).parent.name}/{label}"
        if plain.count(label) > 1 and _is_mesh_file_name(name)
        else label
        for name, label in zip(names, plain)
    ]


def make_object(name: str, seed=0) -> Model:
    """One of :data:`OBJECTS` by name (``tea_box``, ``puncher``, ``teapot``, ``teapot_plain``,
    ``toy_car``, ``spot``), or a mesh file (a path ending in one of :data:`MESH_SUFFIXES`,
    :func:`mesh_object`)."""
    if check_object_name(name):
        return mesh_object(name)
    return OBJECTS[name](seed=seed)
