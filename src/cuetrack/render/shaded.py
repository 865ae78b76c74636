"""Shaded, textured renders of one or more posed models, for synthetic sequences (Section VI).

The paper's experiments run on real video; our synthetic analogues (``cuetrack.synth``)
need images with texture, shading and occluders whose ground truth matches what the
tracking renderer (:mod:`cuetrack.render.tracking`) draws. This module provides them:

* Colour: bilinear texture lookup (``model.uv``, v up, ``model.texture``), else per-vertex
  colours, else a default colour.
* Lighting: ambient + Lambert diffuse + optional Blinn-Phong specular from one directional
  light in the world frame; two-sided (normals are turned towards the viewer). Smooth
  vertex normals, except on faces whose vertex normals deviate from the face normal by
  more than a crease angle (boxes, sharp edges), which are shaded flat.
* Anti-aliasing: the colour image is rendered at ``supersample`` times the resolution and
  box-downsampled; ``coverage`` is the downsampled per-object mask. ``object_ids`` and
  ``depth`` come from a separate pixel-centre render at full resolution with the same
  rasteriser as the tracking renderer, so ``object_ids == k`` equals the tracking
  silhouette of object k wherever it is not occluded.
* All objects share one z-buffer, so occluders hide what lies behind them.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from cuetrack.camera import Camera
from cuetrack.errors import ConfigError, InputError, ShapeError
from cuetrack.geometry.chain import Pose
from cuetrack.model.mesh import Model
from cuetrack.render.rasterizer import rasterize
from cuetrack.render.tracking import project_model

__all__ = ["Lighting", "ShadedRender", "fit_background", "render_shaded"]


@dataclass(frozen=True, kw_only=True)
class Lighting:
    """Ambient + one directional light (world frame).

    Attributes
    ----------
    ambient : float
        Ambient factor, default 0.35.
    diffuse : float
        Lambert factor, default 0.65 (ambient + diffuse = 1: a surface facing the light
        shows its full albedo).
    specular : float
        Blinn-Phong highlight strength (fraction of white), default 0 (none).
    shininess : float
        Blinn-Phong exponent, default 20.
    direction_world : tuple of float
        Direction the light comes *from* (points from the surface towards the light),
        normalised to unit length; default (0.3, -0.5, 0.8).
    """

    ambient: float = 0.35
    diffuse: float = 0.65
    specular: float = 0.0
    shininess: float = 20.0
    direction_world: tuple = (0.3, -0.5, 0.8)

    def __post_init__(self):
        for name in ("ambient", "diffuse", "specular", "shininess"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"expected a finite value >= 0 for `{name}`, got {value!r}")
        direction = np.asarray(self.direction_world, dtype=np.float64)
        if (
            direction.shape != (3,)
            or not np.all(np.isfinite(direction))
            or np.linalg.norm(direction) < 1e-12
        ):
            raise ConfigError(
                f"expected a non-zero 3-vector for `direction_world`, got {self.direction_world!r}"
            )
        object.__setattr__(
            self, "direction_world", tuple(float(v) for v in direction / np.linalg.norm(direction))
        )


@dataclass
class ShadedRender:
    """Output of :func:`render_shaded`.

    Attributes
    ----------
    image : (H, W, 3) uint8 or (H, W) uint8
        RGB (grey when rendered with ``grey=True``), anti-aliased.
    object_ids : (H, W) int32
        Index into ``objects`` of the visible surface at each pixel centre, -1 background.
    depth : (H, W) float32
        Camera z of the visible surface at each pixel centre, ``+inf`` background.
    coverage : list of (H, W) float32
        Per object: fraction of the pixel's supersamples showing it, in [0, 1].
    """

    image: np.ndarray
    object_ids: np.ndarray
    depth: np.ndarray
    coverage: list


# -- shading kernel -------------------------------------------------------------------------
@njit(cache=True, nogil=True)
def _shade_kernel(
    triangle_ids,
    barycentrics,
    face_lo,
    face_hi,
    faces,
    positions,
    normals,
    face_normals,
    flat_faces,
    uv,
    colors,
    texture,
    mode,
    eye,
    light,
    ambient,
    diffuse,
    specular,
    shininess,
    out,
):
    """Shade the pixels showing faces [face_lo, face_hi) of one object into ``out`` (h, w, 3).

    Face ``f`` of the render is row ``f - face_lo`` of the object's own arrays.
    mode 0: one colour ``colors[0]``; 1: vertex colours; 2: bilinear texture at ``uv``.
    """
    h, w = triangle_ids.shape
    # Below this cosine the highlight adds less than half a grey level: skip the power.
    specular_cutoff = 1.0
    if specular > 0.0:
        specular_cutoff = min(1.0, (0.5 / (255.0 * specular)) ** (1.0 / max(shininess, 1e-6)))
    tex_h = texture.shape[0]
    tex_w = texture.shape[1]
    for row in range(h):
        for col in range(w):
            f = triangle_ids[row, col]
            if f < face_lo or f >= face_hi:
                continue
            f -= face_lo
            b0 = barycentrics[row, col, 0]
            b1 = barycentrics[row, col, 1]
            b2 = barycentrics[row, col, 2]
            i0 = faces[f, 0]
            i1 = faces[f, 1]
            i2 = faces[f, 2]
            px = b0 * positions[i0, 0] + b1 * positions[i1, 0] + b2 * positions[i2, 0]
            py = b0 * positions[i0, 1] + b1 * positions[i1, 1] + b2 * positions[i2, 1]
            pz = b0 * positions[i0, 2] + b1 * positions[i1, 2] + b2 * positions[i2, 2]
            if flat_faces[f]:
                nx = face_normals[f, 0]
                ny = face_normals[f, 1]
                nz = face_normals[f, 2]
            else:
                nx = b0 * normals[i0, 0] + b1 * normals[i1, 0] + b2 * normals[i2, 0]
                ny = b0 * normals[i0, 1] + b1 * normals[i1, 1] + b2 * normals[i2, 1]
                nz = b0 * normals[i0, 2] + b1 * normals[i1, 2] + b2 * normals[i2, 2]
            norm = np.sqrt(nx * nx + ny * ny + nz * nz)
            if norm > 0.0:
                nx /= norm
                ny /= norm
                nz /= norm
            vx = eye[0] - px
            vy = eye[1] - py
            vz = eye[2] - pz
            vnorm = np.sqrt(vx * vx + vy * vy + vz * vz)
            if vnorm > 0.0:
                vx /= vnorm
                vy /= vnorm
                vz /= vnorm
            if nx * vx + ny * vy + nz * vz < 0.0:
                # Two-sided lighting: the side the camera sees.
                nx = -nx
                ny = -ny
                nz = -nz
            lambert = nx * light[0] + ny * light[1] + nz * light[2]
            lambert = max(lambert, 0.0)
            highlight = 0.0
            if specular_cutoff < 1.0 and lambert > 0.0:
                hx = light[0] + vx
                hy = light[1] + vy
                hz = light[2] + vz
                hnorm = np.sqrt(hx * hx + hy * hy + hz * hz)
                if hnorm > 0.0:
                    cos_h = (nx * hx + ny * hy + nz * hz) / hnorm
                    if cos_h > specular_cutoff:
                        highlight = specular * 255.0 * cos_h**shininess
            factor = ambient + diffuse * lambert
            if mode == 2:
                u = b0 * uv[i0, 0] + b1 * uv[i1, 0] + b2 * uv[i2, 0]
                v = b0 * uv[i0, 1] + b1 * uv[i1, 1] + b2 * uv[i2, 1]
                if u < 0.0 or u > 1.0:
                    u -= np.floor(u)
                if v < 0.0 or v > 1.0:
                    v -= np.floor(v)
                # Texel centres at (i + 0.5) / size; v up: row 0 is v = 1.
                tx = min(max(u * tex_w - 0.5, 0.0), tex_w - 1.0)
                ty = min(max((1.0 - v) * tex_h - 0.5, 0.0), tex_h - 1.0)
                tx0 = int(tx)
                ty0 = int(ty)
                tx1 = min(tx0 + 1, tex_w - 1)
                ty1 = min(ty0 + 1, tex_h - 1)
                fx = tx - tx0
                fy = ty - ty0
            for c in range(3):
                if mode == 0:
                    albedo = colors[0, c]
                elif mode == 1:
                    albedo = b0 * colors[i0, c] + b1 * colors[i1, c] + b2 * colors[i2, c]
                else:
                    top = (1.0 - fx) * texture[ty0, tx0, c] + fx * texture[ty0, tx1, c]
                    bottom = (1.0 - fx) * texture[ty1, tx0, c] + fx * texture[ty1, tx1, c]
                    albedo = (1.0 - fy) * top + fy * bottom
                value = albedo * factor + highlight
                out[row, col, c] = min(max(value, 0.0), 255.0)


@njit(cache=True, nogil=True)
def _resolve_samples_kernel(fine_colour, triangle_ids, face_object, factor, base, image, coverage):
    """Box filter of the supersampled render over the background, and per-object coverage.

    ``image[row, col] = (sum of object samples + background * background samples) / factor**2``
    where the background is constant over the block (it is the full-resolution image);
    ``coverage[k, row, col]`` is the fraction of samples showing object k.
    """
    h, w, _ = image.shape
    scale = 1.0 / (factor * factor)
    for row in range(h):
        for col in range(w):
            r = 0.0
            g = 0.0
            b = 0.0
            covered = 0
            for i in range(factor):
                for j in range(factor):
                    fr = row * factor + i
                    fc = col * factor + j
                    f = triangle_ids[fr, fc]
                    if f >= 0:
                        covered += 1
                        coverage[face_object[f], row, col] += scale
                        r += fine_colour[fr, fc, 0]
                        g += fine_colour[fr, fc, 1]
                        b += fine_colour[fr, fc, 2]
            rest = (factor * factor - covered) * scale
            image[row, col, 0] = r * scale + rest * base[row, col, 0]
            image[row, col, 1] = g * scale + rest * base[row, col, 1]
            image[row, col, 2] = b * scale + rest * base[row, col, 2]


def _vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) area-weighted unit vertex normals (as ``Model.vertex_normals``, with bincount)."""
    n = np.cross(
        vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]]
    )
    out = np.zeros_like(vertices)
    num = vertices.shape[0]
    for c in range(3):
        for i in range(3):
            out[:, c] += np.bincount(faces[:, i], weights=n[:, c], minlength=num)
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-300), n


# -- helpers --------------------------------------------------------------------------------
def _as_rgb(image, name: str) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=2)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise ShapeError(
            f"expected an (H, W), (H, W, 3) or (H, W, 4) image for `{name}`, "
            f"got shape {image.shape}"
        )
    image = image[..., :3]
    if image.dtype != np.uint8:
        if image.dtype.kind == "f" and image.size and image.max() <= 1.0:
            image = image * 255.0
        image = np.clip(np.rint(image), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(image)


def fit_background(background, width: int, height: int) -> np.ndarray:
    """Resize ``background`` to cover ``width`` x ``height`` (aspect kept) and crop the centre.

    Parameters
    ----------
    background : (h, w) or (h, w, 3) uint8

    Returns
    -------
    (height, width, 3) uint8
    """
    image = _as_rgb(background, "background")
    h, w = image.shape[:2]
    if h == 0 or w == 0:
        raise ShapeError(f"expected a non-empty image for `background`, got shape {image.shape}")
    if (h, w) == (height, width):
        return image
    scale = max(width / w, height / h)
    new_w = max(width, int(np.ceil(w * scale)))
    new_h = max(height, int(np.ceil(h * scale)))
    interpolation = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    resized = cv2.resize(image, (new_w, new_h), interpolation=interpolation)
    x0 = (new_w - width) // 2
    y0 = (new_h - height) // 2
    return np.ascontiguousarray(resized[y0 : y0 + height, x0 : x0 + width])


def _material(model: Model, default_color):
    """(mode, colors, uv, texture) arrays for the kernel."""
    num_vertices = model.vertices.shape[0]
    empty_uv = np.zeros((num_vertices, 2))
    empty_texture = np.zeros((1, 1, 3), dtype=np.uint8)
    if model.uv is not None and model.texture is not None:
        texture = _as_rgb(model.texture, "model.texture")
        return 2, np.zeros((1, 3)), np.ascontiguousarray(model.uv, dtype=np.float64), texture
    if model.vertex_colors is not None:
        colors = np.asarray(model.vertex_colors, dtype=np.float64)
        if colors.shape != (num_vertices, 3):
            raise ShapeError(
                f"expected (V, 3) for `vertex_colors` of model `{model.name}`, got {colors.shape}"
            )
        return 1, np.ascontiguousarray(colors), empty_uv, empty_texture
    return 0, default_color[None, :], empty_uv, empty_texture


def _finish(image: np.ndarray, grey: bool) -> np.ndarray:
    """Float RGB (H, W, 3) -> uint8 RGB, or uint8 grey (ITU-R 601 luma)."""
    if grey:
        image = image @ np.array([0.299, 0.587, 0.114], dtype=np.float32)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


# -- public ---------------------------------------------------------------------------------
def render_shaded(
    objects,
    camera: Camera,
    background=None,
    lighting: Lighting = Lighting(),
    supersample: int = 2,
    grey: bool = False,
    default_color=(180, 180, 180),
    *,
    crease_angle_deg: float = 40.0,
    z_near: float = 1e-2,
) -> ShadedRender:
    """Render posed models into one image with shading, texture and anti-aliasing.

    Parameters
    ----------
    objects : list of (Model, Pose)
        Everything in the scene (the tracked object, occluders); one shared z-buffer.
    camera : Camera
        Output size is ``camera.height`` x ``camera.width``; distortion is applied per vertex.
    background : None, (h, w) uint8 or (h, w, 3) uint8
        Resized to cover the image and centre-cropped (:func:`fit_background`); None: black.
    lighting : Lighting
    supersample : int
        Colour image rendered at this factor and box-downsampled; default 2.
    grey : bool
        Return a grey image (ITU-R 601 luma of the RGB render).
    default_color : tuple of 3 int or int
        RGB albedo of models without texture or vertex colours; default (180, 180, 180).
    crease_angle_deg : float
        Faces with a vertex normal more than this far from the face normal are shaded flat;
        default 40 degrees.
    z_near : float
        Near plane, metres; default 0.01 (as the tracking renderer).

    Returns
    -------
    ShadedRender
    """
    if not isinstance(camera, Camera):
        raise InputError(f"expected a Camera for `camera`, got {type(camera).__name__}")
    if not isinstance(lighting, Lighting):
        raise InputError(f"expected a Lighting for `lighting`, got {type(lighting).__name__}")
    if int(supersample) != supersample or supersample < 1:
        raise InputError(f"expected an integer >= 1 for `supersample`, got {supersample!r}")
    supersample = int(supersample)
    objects = list(objects)
    for i, item in enumerate(objects):
        if not (
            isinstance(item, (tuple, list))
            and len(item) == 2
            and isinstance(item[0], Model)
            and isinstance(item[1], Pose)
        ):
            raise InputError(
                f"expected (Model, Pose) pairs for `objects`, "
                f"got {type(item).__name__} at index {i}"
            )
    color = np.asarray(default_color, dtype=np.float64)
    if color.ndim == 0:
        color = np.repeat(color, 3)
    if color.shape != (3,) or not np.all((color >= 0) & (color <= 255)):
        raise InputError(
            f"expected 3 values in [0, 255] for `default_color`, got {default_color!r}"
        )
    width, height = camera.width, camera.height

    # Posed geometry, concatenated: one z-buffer for all objects.
    cos_crease = np.cos(np.radians(crease_angle_deg))
    parts = []
    offset = face_offset = 0
    for model, pose in objects:
        world, points_camera, projected = project_model(model, pose, camera, z_near)
        vertex_normals, cross = _vertex_normals(world, model.faces)
        unit = cross / np.maximum(np.linalg.norm(cross, axis=1, keepdims=True), 1e-300)
        deviation = np.einsum("fj,fkj->fk", unit, vertex_normals[model.faces])
        parts.append(
            {
                "model": model,
                "world": world,
                "camera": points_camera,
                "pixels": projected,
                "normals": vertex_normals,
                "face_normals": unit,
                "flat": np.ascontiguousarray(np.any(deviation < cos_crease, axis=1)),
                "faces": model.faces + offset,
                "face_range": (face_offset, face_offset + model.faces.shape[0]),
            }
        )
        offset += world.shape[0]
        face_offset += model.faces.shape[0]

    if background is None:
        base = np.zeros((height, width, 3), dtype=np.uint8)
    else:
        base = fit_background(background, width, height)

    if not objects:
        object_ids = np.full((height, width), -1, dtype=np.int32)
        depth = np.full((height, width), np.inf, dtype=np.float32)
        return ShadedRender(_finish(base.astype(np.float32), grey), object_ids, depth, [])

    points_camera = np.concatenate([p["camera"] for p in parts])
    pixels = np.concatenate([p["pixels"] for p in parts])
    faces = np.concatenate([p["faces"] for p in parts])
    face_object = np.repeat(np.arange(len(parts)), [p["model"].faces.shape[0] for p in parts])

    # Full resolution, pixel centres: ids and depth exactly as the tracking renderer.
    raster = rasterize(
        points_camera, pixels, faces, (0, 0, width, height), z_near=z_near, camera=camera
    )
    object_ids = np.where(
        raster.triangle_ids >= 0, face_object[np.maximum(raster.triangle_ids, 0)], -1
    )
    object_ids = object_ids.astype(np.int32)
    depth = raster.depth.astype(np.float32)

    # Colour at supersample x resolution, composed over the background by a box filter.
    if supersample == 1:
        fine = raster
    else:
        fine_camera = camera.with_size(width * supersample, height * supersample)
        fine_pixels = np.full_like(pixels, np.nan)
        front = points_camera[:, 2] >= z_near
        if np.any(front):
            fine_pixels[front] = fine_camera.project_camera_points(points_camera[front])
        fine = rasterize(
            points_camera,
            fine_pixels,
            faces,
            (0, 0, fine_camera.width, fine_camera.height),
            z_near=z_near,
            camera=fine_camera,
        )
    fine_colour = np.zeros(fine.triangle_ids.shape + (3,), dtype=np.float32)
    eye = camera.center_world
    light = np.asarray(lighting.direction_world, dtype=np.float64)
    for part in parts:
        model = part["model"]
        mode, colors, uv, texture = _material(model, color)
        lo, hi = part["face_range"]
        _shade_kernel(
            fine.triangle_ids,
            fine.barycentrics,
            lo,
            hi,
            model.faces,
            part["world"],
            part["normals"],
            part["face_normals"],
            part["flat"],
            uv,
            colors,
            texture,
            mode,
            eye,
            light,
            float(lighting.ambient),
            float(lighting.diffuse),
            float(lighting.specular),
            float(lighting.shininess),
            fine_colour,
        )
    image = np.empty((height, width, 3), dtype=np.float32)
    coverage = np.zeros((len(parts), height, width), dtype=np.float32)
    _resolve_samples_kernel(
        fine_colour,
        fine.triangle_ids,
        face_object.astype(np.int64),
        supersample,
        base.astype(np.float32),
        image,
        coverage,
    )
    return ShadedRender(_finish(image, grey), object_ids, depth, list(coverage))
