"""Tests of the rasteriser, the tracking renderer and the shaded renderer."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import Delaunay

from cuetrack.camera import Camera, intrinsics_from_fov, look_at
from cuetrack.errors import ConfigError, CuetrackError, InputError, ShapeError
from cuetrack.geometry.chain import Joint, KinematicTree, Pose, Segment
from cuetrack.geometry.twist import exp_twist
from cuetrack.model.mesh import Model
from cuetrack.render.rasterizer import rasterize
from cuetrack.render.shaded import Lighting, fit_background, render_shaded
from cuetrack.render.tracking import render_tracking, render_tracking_all, signed_distance


# -- fixtures ---------------------------------------------------------------------------------
@pytest.fixture
def rng():
    return np.random.default_rng(7)


@pytest.fixture(scope="module")
def sphere_model():
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=0.2)
    return Model(mesh.vertices, mesh.faces, name="sphere")


@pytest.fixture(scope="module")
def camera():
    """A pinhole camera at the world origin looking along +z (world == camera frame)."""
    return Camera("cam", 320, 240, intrinsics_from_fov(320, 240, 60.0))


@pytest.fixture(scope="module")
def distorted_camera():
    world2camera = look_at([0.4, -1.6, 0.5], [0.05, 0.0, 0.1])
    return Camera(
        "dist",
        320,
        240,
        intrinsics_from_fov(320, 240, 55.0),
        dist=np.array([-0.12, 0.03, 0.001, -0.0008, 0.0]),
        world2camera=world2camera,
    )


def translation(x, y, z):
    t = np.eye(4)
    t[:3, 3] = [x, y, z]
    return t


def pixel_grid(roi):
    x0, y0, x1, y1 = roi
    ys, xs = np.mgrid[y0:y1, x0:x1]
    return np.stack([xs, ys], axis=-1).astype(np.float64)


def two_segment_model():
    """Two stacked boxes joined by a hinge about x at z = 0.15 (segment 1 above it)."""
    lower = trimesh.creation.box(extents=[0.08, 0.06, 0.15])
    lower = lower.subdivide().subdivide()
    lower.apply_translation([0, 0, 0.075])
    upper = trimesh.creation.box(extents=[0.06, 0.05, 0.15])
    upper = upper.subdivide().subdivide()
    upper.apply_translation([0, 0, 0.225])
    mesh = trimesh.util.concatenate([lower, upper])
    labels = np.concatenate([np.zeros(len(lower.vertices), int), np.ones(len(upper.vertices), int)])
    tree = KinematicTree(
        [Joint("hinge", -1, np.array([1.0, 0, 0]), np.array([0, 0, 0.15]))],
        [Segment("lower", -1), Segment("upper", 0)],
    )
    return Model(mesh.vertices, mesh.faces, tree, labels, name="hinge")


def reprojection_errors(render, model, pose):
    rows, cols = np.nonzero(render.mask)
    points = render.points_model[rows, cols].astype(np.float64)
    segments = render.segment_ids[rows, cols]
    world = model.tree.posed_points(pose, points, segments)
    pixels = render.camera.project(world)
    expected = np.stack([cols, rows], axis=1) + render.offset
    return np.linalg.norm(pixels - expected, axis=1)


# -- rasteriser -------------------------------------------------------------------------------
def coverage_count(points_2d, triangles, roi):
    """Number of triangles covering each pixel (each triangle rasterised on its own)."""
    x0, y0, x1, y1 = roi
    count = np.zeros((y1 - y0, x1 - x0), dtype=int)
    vertices = np.concatenate([points_2d, np.ones((len(points_2d), 1))], axis=1)
    for tri in triangles:
        raster = rasterize(vertices, points_2d, tri[None], roi)
        count += raster.mask
    return count


def test_fill_rule_grid_edges_through_pixel_centres():
    # A 10x10 px square split into triangles whose edges (and vertices) pass exactly through
    # pixel centres: every pixel is covered exactly once, top/left boundary in, bottom/right out.
    xs, ys = np.meshgrid(np.arange(2, 13, 2.0), np.arange(2, 13, 2.0))
    points = np.stack([xs.ravel(), ys.ravel()], axis=1)
    triangles = Delaunay(points).simplices
    count = coverage_count(points, triangles, (0, 0, 16, 16))
    expected = np.zeros((16, 16), dtype=int)
    expected[2:12, 2:12] = 1
    np.testing.assert_array_equal(count, expected)


def test_fill_rule_random_triangulation_no_gaps_no_overlaps(rng):
    points = np.concatenate(
        [rng.uniform(3, 37, size=(40, 2)), np.round(rng.uniform(3, 37, size=(20, 2)))]
    )
    tri = Delaunay(points)
    count = coverage_count(points, tri.simplices, (0, 0, 40, 40))
    assert count.max() == 1
    centres = pixel_grid((0, 0, 40, 40)).reshape(-1, 2)
    simplex = tri.find_simplex(centres)
    inside = simplex >= 0
    # Exclude centres on the hull boundary (the fill rule gives them to no triangle there).
    transform = tri.transform[simplex[inside]]
    bary = np.einsum("nij,nj->ni", transform[:, :2], centres[inside] - transform[:, 2])
    bary = np.concatenate([bary, 1 - bary.sum(1, keepdims=True)], axis=1)
    on_hull = np.zeros(inside.sum(), bool)
    for k in range(3):
        neighbour = tri.neighbors[simplex[inside], k]
        on_hull |= (neighbour < 0) & (np.abs(bary[:, k]) < 1e-9)
    interior = np.flatnonzero(inside)[~on_hull]
    assert interior.size > 800
    # Every interior pixel centre is covered exactly once.
    np.testing.assert_array_equal(count.ravel()[interior], 1)
    assert count.ravel()[~inside].max() == 0


def test_rasterize_depth_perspective_correct():
    # A tilted plane z = 1 + 0.5 x: depth at every pixel matches the ray-plane intersection.
    k = np.array([[100.0, 0, 32], [0, 100.0, 32], [0, 0, 1]])
    camera = Camera("c", 64, 64, k)
    corners = np.array([[-0.3, -0.3], [0.3, -0.3], [0.3, 0.3], [-0.3, 0.3]])
    vertices = np.concatenate([corners, (1 + 0.5 * corners[:, :1])], axis=1)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    raster = rasterize(
        vertices, camera.project_camera_points(vertices), faces, (0, 0, 64, 64), camera=camera
    )
    grid = pixel_grid((0, 0, 64, 64))
    xn = (grid[..., 0] - 32) / 100
    z = 1 / (1 - 0.5 * xn)
    assert raster.mask.sum() > 1000
    np.testing.assert_allclose(raster.depth[raster.mask], z[raster.mask], rtol=1e-10)
    # Barycentrics are 3D weights: the interpolated point lies on the pixel's ray.
    tri = faces[raster.triangle_ids[raster.mask]]
    points = np.einsum("nk,nkj->nj", raster.barycentrics[raster.mask], vertices[tri])
    np.testing.assert_allclose(points[:, 0] / points[:, 2], xn[raster.mask], atol=1e-12)


def test_rasterize_rejects_bad_input():
    vertices = np.array([[0, 0, 1.0], [1, 0, 1], [0, 1, 1]])
    pixels = vertices[:, :2] * 10
    with pytest.raises(ShapeError, match="roi"):
        rasterize(vertices, pixels, [[0, 1, 2]], (0, 0, 10))
    with pytest.raises(InputError, match="roi"):
        rasterize(vertices, pixels, [[0, 1, 2]], (5, 0, 2, 10))
    with pytest.raises(InputError, match="face indices"):
        rasterize(vertices, pixels, [[0, 1, 3]], (0, 0, 10, 10))
    with pytest.raises(ShapeError, match="vertices_pixels"):
        rasterize(vertices, pixels[:2], [[0, 1, 2]], (0, 0, 10, 10))
    with pytest.raises(InputError, match="z_near"):
        rasterize(vertices, pixels, [[0, 1, 2]], (0, 0, 10, 10), z_near=0.0)


# -- tracking renderer: sphere ------------------------------------------------------------------
SPHERE_CENTRE = np.array([0.45, 0.25, 1.5])  # off-axis: the silhouette is a true ellipse


def analytic_sphere(camera, centre, radius, roi):
    """Pixel-centre silhouette (the projected conic) and ray-sphere depth of a true sphere."""
    grid = pixel_grid(roi)
    k = camera.K
    d = np.stack(
        [
            (grid[..., 0] - k[0, 2]) / k[0, 0],
            (grid[..., 1] - k[1, 2]) / k[1, 1],
            np.ones(grid.shape[:2]),
        ],
        axis=-1,
    )
    # Ray p = t d: |t d - c|^2 = r^2 -> (d.d) t^2 - 2 (d.c) t + c.c - r^2 = 0; the conic is the
    # discriminant's sign.
    a = (d * d).sum(-1)
    b = (d * centre).sum(-1)
    disc = b * b - a * (centre @ centre - radius**2)
    inside = disc > 0
    t = (b - np.sqrt(np.maximum(disc, 0))) / a
    cos_incidence = np.sqrt(np.maximum(disc, 0)) / (np.sqrt(a) * radius)
    return inside, t, cos_incidence


def test_sphere_silhouette_matches_conic_and_depth(sphere_model, camera):
    pose = Pose(translation(*SPHERE_CENTRE))
    render = render_tracking(sphere_model, pose, camera, roi=None)
    inside, depth, cos_incidence = analytic_sphere(camera, SPHERE_CENTRE, 0.2, render.roi)
    # The projection really is an ellipse, not a circle.
    rows, cols = np.nonzero(inside)
    axes = np.linalg.eigvalsh(np.cov(np.stack([cols, rows])))
    assert np.sqrt(axes[1] / axes[0]) > 1.04
    iou = (render.mask & inside).sum() / (render.mask | inside).sum()
    assert iou > 0.99
    # The inscribed polyhedron lies inside the sphere by at most its sagitta; along a ray this
    # grows as 1 / cos(incidence). Check pixels away from the rim.
    mesh = trimesh.Trimesh(sphere_model.vertices, sphere_model.faces, process=False)
    sagitta = 0.2 - np.linalg.norm(mesh.triangles_center, axis=1).min()
    ok = render.mask & inside & (cos_incidence > 0.5)
    error = render.depth[ok] - depth[ok]
    assert ok.sum() > 3000
    assert np.all(error >= -1e-6)
    assert np.all(error <= 1.05 * sagitta / cos_incidence[ok])
    # Outside the silhouette: -1 / +inf.
    assert np.all(np.isinf(render.depth[~render.mask]))
    assert np.all(render.triangle_ids[~render.mask] == -1)
    assert np.all(render.segment_ids[render.mask] == 0)


def test_sphere_points_reproject_exactly(sphere_model, camera, distorted_camera):
    rotation = exp_twist(np.array([0, 0, 0, 0.3, -0.5, 0.2]))
    for cam, object2world in (
        (camera, translation(*SPHERE_CENTRE) @ rotation),
        (distorted_camera, rotation),
    ):
        pose = Pose(object2world)
        render = render_tracking(sphere_model, pose, cam)
        assert render.mask.sum() > 2000
        # Exact up to the float32 storage of points_model (~1e-6 px at this scale). Linear
        # interpolation in distorted pixel space would give ~2.5e-4 px here: the threshold
        # tells the two apart.
        assert reprojection_errors(render, sphere_model, pose).max() < 2e-5
        # Points lie on the model surface (within the tessellation).
        radius = np.linalg.norm(render.points_model[render.mask], axis=1)
        assert np.all((radius < 0.2 + 1e-6) & (radius > 0.19))


def test_articulated_points_reproject_in_bent_pose(camera):
    model = two_segment_model()
    world2camera = look_at([0.7, -0.6, 0.4], [0, 0, 0.18])
    cam = Camera("side", 320, 240, camera.K, world2camera=world2camera)
    pose = Pose(exp_twist(np.array([0, 0, 0, 0, 0, 0.4])), np.array([0.9]))
    render = render_tracking(model, pose, cam)
    counts = np.bincount(render.segment_ids[render.mask], minlength=2)
    assert counts.min() > 500
    assert reprojection_errors(render, model, pose).max() < 2e-5
    # Rest-frame points of the upper segment lie on the upper box.
    upper = render.points_model[render.segment_ids == 1]
    assert upper[:, 2].min() > 0.15 - 1e-6
    # Using the wrong (root) transform for segment 1 would not re-project: sanity of the test.
    rows, cols = np.nonzero(render.segment_ids == 1)
    wrong = model.tree.posed_points(
        pose, render.points_model[rows, cols].astype(float), np.zeros(rows.size, int)
    )
    assert (
        np.median(
            np.linalg.norm(cam.project(wrong) - np.stack([cols, rows], 1) - render.offset, axis=1)
        )
        > 5
    )


# -- tracking renderer: visibility, ROI, sdf, near plane --------------------------------------
def test_visible_vertices_front_not_back(sphere_model, camera):
    pose = Pose(translation(*SPHERE_CENTRE))
    render = render_tracking(sphere_model, pose, camera)
    vertices = sphere_model.vertices + SPHERE_CENTRE
    to_camera = -vertices / np.linalg.norm(vertices, axis=1, keepdims=True)
    facing = (sphere_model.vertices / 0.2 * to_camera).sum(1)
    assert np.all(render.visible_vertices[facing > 0.05])
    # Back vertices within a pixel of the rim count as visible; farther ones are hidden.
    assert not np.any(render.visible_vertices[facing < -0.4])
    # A vertex hidden behind an occluding object: put a plate in front of part of the sphere.
    plate = trimesh.creation.box(extents=[0.6, 0.6, 0.01])
    plate.apply_translation(SPHERE_CENTRE + [0.2, 0, -0.3])
    combined = Model(
        np.concatenate([sphere_model.vertices + SPHERE_CENTRE, plate.vertices]),
        np.concatenate([sphere_model.faces, plate.faces + len(sphere_model.vertices)]),
    )
    occluded = render_tracking(combined, Pose(np.eye(4)), camera)
    num = len(sphere_model.vertices)
    behind_plate = render.visible_vertices & (vertices[:, 0] > SPHERE_CENTRE[0] + 0.02)
    assert behind_plate.sum() > 50
    assert not np.any(occluded.visible_vertices[:num][behind_plate])


def test_roi_render_equals_crop_of_full(distorted_camera):
    model = two_segment_model()
    pose = Pose(exp_twist(np.array([0.02, 0.01, 0, 0, 0, -0.3])), np.array([-0.7]))
    full = render_tracking(model, pose, distorted_camera, roi=None)
    auto = render_tracking(model, pose, distorted_camera, roi="auto")
    x0, y0, x1, y1 = auto.roi
    assert (x1 - x0) * (y1 - y0) < 0.5 * 320 * 240
    # The whole silhouette and a margin lie inside the automatic ROI.
    rows, cols = np.nonzero(full.mask)
    assert (
        cols.min() >= x0 + 16
        and cols.max() < x1 - 16
        and rows.min() >= y0 + 16
        and rows.max() < y1 - 16
    )
    crop = (slice(y0, y1), slice(x0, x1))
    np.testing.assert_array_equal(auto.triangle_ids, full.triangle_ids[crop])
    np.testing.assert_array_equal(auto.depth, full.depth[crop])
    np.testing.assert_array_equal(auto.points_model, full.points_model[crop])
    np.testing.assert_array_equal(auto.segment_ids, full.segment_ids[crop])
    np.testing.assert_array_equal(auto.visible_vertices, full.visible_vertices)
    np.testing.assert_allclose(auto.sdf, full.sdf[crop], atol=1e-4)
    # An explicit ROI cutting the object is still the crop.
    roi = (x0 + 20, y0 + 10, x1 - 15, y1 - 30)
    part = render_tracking(model, pose, distorted_camera, roi=roi)
    np.testing.assert_array_equal(
        part.triangle_ids, full.triangle_ids[roi[1] : roi[3], roi[0] : roi[2]]
    )
    assert part.paste(part.mask, False).sum() == part.mask.sum()
    # Coordinate helpers and lookups.
    pixels, points, segments = auto.contour()
    np.testing.assert_allclose(auto.to_image(auto.to_roi(pixels)), pixels)
    found, found_segments, valid = full.lookup(pixels)
    assert np.all(valid)
    np.testing.assert_allclose(found, points)
    np.testing.assert_array_equal(found_segments, segments)


def test_contour_pixels_on_silhouette_boundary(sphere_model, camera):
    render = render_tracking(sphere_model, Pose(translation(*SPHERE_CENTRE)), camera)
    pixels, points, segments = render.contour()
    assert np.all(segments == 0)
    assert pixels.shape[0] > 100 and points.shape == (pixels.shape[0], 3)
    local = render.to_roi(pixels).astype(int)
    assert np.all(render.mask[local[:, 1], local[:, 0]])
    np.testing.assert_allclose(render.sdf[local[:, 1], local[:, 0]], 0.5, atol=1e-6)
    # Contour points are near the rim: their view ray is nearly tangent to the surface.
    world = points + SPHERE_CENTRE
    cos = np.abs((points / 0.2 * world / np.linalg.norm(world, axis=1, keepdims=True)).sum(1))
    assert np.median(cos) < 0.2


def test_signed_distance_disc():
    h, w = 80, 90
    centre = np.array([41.3, 37.8])
    radius = 20.0
    ys, xs = np.mgrid[0:h, 0:w]
    distance = np.hypot(xs - centre[0], ys - centre[1])
    mask = distance < radius
    sdf = signed_distance(mask)
    assert sdf.dtype == np.float32
    assert np.all(sdf[mask] > 0) and np.all(sdf[~mask] < 0)
    np.testing.assert_allclose(sdf, radius - distance, atol=0.75)
    assert signed_distance(np.zeros((4, 5), bool)).max() < 0
    with pytest.raises(ShapeError, match="mask"):
        signed_distance(np.zeros(5, bool))


def test_render_sdf_sign_matches_mask(sphere_model, camera):
    render = render_tracking(sphere_model, Pose(translation(*SPHERE_CENTRE)), camera)
    assert np.array_equal(render.sdf > 0, render.mask)
    assert (
        render_tracking(
            sphere_model, Pose(translation(*SPHERE_CENTRE)), camera, compute_sdf=False
        ).sdf
        is None
    )


def test_near_plane_ground_plane_through_camera():
    # A large ground square passes under and behind the camera: both of its triangles cross
    # the near plane. Clipping must draw exactly the part in front.
    camera = Camera(
        "c",
        160,
        120,
        intrinsics_from_fov(160, 120, 90.0),
        world2camera=look_at([0, 0, 1.0], [0, 3.0, 0.2]),
    )
    square = np.array([[-20, -20, 0], [20, -20, 0], [20, 20, 0], [-20, 20, 0.0]])
    # Model requires a 3D extent: add a tiny far-away triangle.
    far = np.array([[0, 30, 5], [0.1, 30, 5], [0, 30, 5.1]])
    model = Model(np.concatenate([square, far]), np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6]]))
    render = render_tracking(model, Pose(np.eye(4)), camera)
    assert render.roi == (0, 0, 160, 120)
    grid = pixel_grid(render.roi).reshape(-1, 2)
    rays = camera.rays_world(grid)
    t = -1.0 / rays[:, 2]
    hit = (rays[:, 2] < 0) & (np.abs(t * rays[:, 0]) < 20) & (np.abs(t * rays[:, 1]) < 20)
    ground = (render.triangle_ids.ravel() <= 1) & (render.triangle_ids.ravel() >= 0)
    assert hit.sum() > 5000
    assert np.mean(ground == hit) > 0.995
    both = ground & hit
    points_world = (camera.center_world + t[:, None] * rays)[both]
    depth = camera.world_to_camera(points_world)[:, 2]
    np.testing.assert_allclose(render.depth.ravel()[both], depth, rtol=1e-5)
    assert np.all(np.isfinite(render.points_model[render.mask]))
    np.testing.assert_allclose(
        render.points_model[render.mask][:, 2][ground[render.mask.ravel()]], 0, atol=1e-5
    )
    # float32 points up to 20 m from the origin: ~1e-5 px.
    assert reprojection_errors(render, model, Pose(np.eye(4))).max() < 1e-4


def _render_without_culling(model, pose, camera, **options):
    sign = model.back_face_sign
    model.__dict__["back_face_sign"] = 0
    try:
        return render_tracking(model, pose, camera, **options)
    finally:
        model.__dict__["back_face_sign"] = sign


@pytest.mark.parametrize("inverted", [False, True])
def test_culling_back_faces_of_a_closed_mesh_changes_nothing(rng, distorted_camera, inverted):
    # The first surface a ray from outside meets is a front face: the render without the back
    # faces is the same, pixel for pixel, in a distorted camera and with either winding.
    # a torus hides parts of itself: front faces behind front faces, back faces in between
    mesh = trimesh.creation.torus(major_radius=0.12, minor_radius=0.04)
    faces = mesh.faces[:, ::-1] if inverted else mesh.faces
    model = Model(mesh.vertices * [1.0, 0.8, 1.2], faces)
    assert model.back_face_sign == (-1 if inverted else 1)
    for _ in range(4):
        pose = Pose(exp_twist(np.concatenate([rng.normal(scale=0.05, size=3), rng.normal(size=3)])))
        culled = render_tracking(model, pose, distorted_camera)
        full = _render_without_culling(model, pose, distorted_camera)
        assert culled.mask.sum() > 500
        np.testing.assert_array_equal(culled.triangle_ids, full.triangle_ids)
        np.testing.assert_array_equal(culled.depth, full.depth)
        np.testing.assert_array_equal(culled.points_model, full.points_model)
        np.testing.assert_array_equal(culled.visible_vertices, full.visible_vertices)


def test_a_closed_mesh_cut_by_the_near_plane_shows_its_inside(camera):
    # A box around the camera's near plane: the part in front of the plane is seen from inside
    # (its back faces), so nothing is culled there.
    box = trimesh.creation.box((0.4, 0.3, 0.4))
    model = Model(box.vertices, box.faces)
    assert model.back_face_sign == 1
    pose = Pose(translation(0.05, 0.0, 0.1))  # z from -0.1 to 0.3: the plane z = 0.01 cuts it
    culled = render_tracking(model, pose, camera, roi=None)
    full = _render_without_culling(model, pose, camera, roi=None)
    assert culled.mask.mean() > 0.5
    np.testing.assert_array_equal(culled.triangle_ids, full.triangle_ids)
    np.testing.assert_array_equal(culled.depth, full.depth)


def test_object_behind_camera_renders_empty(sphere_model, camera):
    render = render_tracking(sphere_model, Pose(translation(0, 0, -2.0)), camera)
    assert render.is_empty and render.roi == (0, 0, 0, 0)
    assert not render.visible_vertices.any()
    outside = render_tracking(sphere_model, Pose(translation(5.0, 0, 1.0)), camera)
    assert outside.is_empty and outside.mask.size == 0


def test_render_tracking_all_and_bad_input(sphere_model, camera, distorted_camera):
    pose = Pose(translation(*SPHERE_CENTRE))
    renders = render_tracking_all(sphere_model, pose, [camera, distorted_camera])
    assert [r.camera.name for r in renders] == ["cam", "dist"]
    same = render_tracking_all(sphere_model, pose, [camera, camera], roi=(0, 0, 100, 100))
    assert all(r.roi == (0, 0, 100, 100) for r in same)
    with pytest.raises(ShapeError, match="one ROI per camera"):
        render_tracking_all(sphere_model, pose, [camera, camera], roi=[(0, 0, 10, 10)] * 3)
    with pytest.raises(InputError, match="roi"):
        render_tracking(sphere_model, pose, camera, roi="everything")
    with pytest.raises(InputError, match="inside the 320x240 image"):
        render_tracking(sphere_model, pose, camera, roi=(0, 0, 400, 100))
    with pytest.raises(InputError, match="Pose"):
        render_tracking(sphere_model, np.eye(4), camera)
    with pytest.raises(CuetrackError):
        render_tracking(sphere_model, Pose(np.eye(4), np.zeros(2)), camera)


# -- shaded renderer -----------------------------------------------------------------------------


def textured_quad(texture):
    """A 1 m square at z = 1 facing the camera at the origin; uv (0, 1) at the image's top left.

    A triangle behind the camera gives the model the 3D extent ``Model`` asks for.
    """
    vertices = np.array(
        [
            [-0.5, -0.5, 1],
            [0.5, -0.5, 1],
            [0.5, 0.5, 1],
            [-0.5, 0.5, 1],
            [0, 0, -1],
            [0.1, 0, -1],
            [0, 0.1, -1.0],
        ]
    )
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0], [0, 0], [0, 0], [0, 0.0]])
    faces = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6]])
    return Model(vertices, faces, uv=uv, texture=texture, name="quad")


def test_shaded_object_ids_equal_tracking_silhouette(sphere_model, distorted_camera):
    model = two_segment_model()
    for mdl, pose in (
        (model, Pose(exp_twist(np.array([0.02, 0, 0, 0, 0, 0.5])), np.array([1.1]))),
        (sphere_model, Pose(translation(0.1, 0.05, 0.1))),
    ):
        shaded = render_shaded([(mdl, pose)], distorted_camera)
        tracking = render_tracking(mdl, pose, distorted_camera, roi=None)
        np.testing.assert_array_equal(shaded.object_ids == 0, tracking.mask)
        np.testing.assert_array_equal(shaded.depth, tracking.depth)
        coverage = shaded.coverage[0]
        assert coverage.min() >= 0 and coverage.max() <= 1
        assert np.all(coverage[tracking.sdf > 1.5] == 1) and np.all(
            coverage[tracking.sdf < -1.5] == 0
        )
        # Anti-aliased edges: fractional coverage along the contour, same area as the mask.
        assert np.any((coverage > 0.1) & (coverage < 0.9))
        assert abs(coverage.sum() - tracking.mask.sum()) < 0.02 * tracking.mask.sum()


def test_shaded_texture_lookup_v_up_bilinear():
    size = 64
    texture = np.zeros((size, size, 3), dtype=np.uint8)
    half = size // 2
    texture[:half, :half] = (255, 0, 0)  # top left of the texture image: v > 0.5, u < 0.5
    texture[:half, half:] = (0, 255, 0)
    texture[half:, :half] = (0, 0, 255)
    texture[half:, half:] = (255, 255, 255)
    gradient = np.tile((np.arange(size) * 4).astype(np.uint8)[None, :, None], (size, 1, 3))
    camera = Camera("c", 200, 200, intrinsics_from_fov(200, 200, 60.0))
    flat_light = Lighting(ambient=1.0, diffuse=0.0)

    def pixel_of_uv(u, v):
        point = np.array([[u - 0.5, 0.5 - v, 1.0]])
        x, y = camera.project_camera_points(point)[0]
        return round(y), round(x)

    quadrants = render_shaded(
        [(textured_quad(texture), Pose(np.eye(4)))], camera, lighting=flat_light
    )
    for (u, v), colour in (
        ((0.25, 0.75), (255, 0, 0)),
        ((0.75, 0.75), (0, 255, 0)),
        ((0.25, 0.25), (0, 0, 255)),
        ((0.75, 0.25), (255, 255, 255)),
    ):
        np.testing.assert_array_equal(quadrants.image[pixel_of_uv(u, v)], colour)
    ramp = render_shaded(
        [(textured_quad(gradient), Pose(np.eye(4)))], camera, lighting=flat_light, supersample=1
    )
    for u in (0.2, 0.37, 0.61, 0.8):
        row, col = pixel_of_uv(u, 0.5)
        # Exact u of that pixel centre on the quad (z = 1): x = (col - cx) / f.
        u_exact = (col - camera.K[0, 2]) / camera.K[0, 0] + 0.5
        expected = np.interp(u_exact * size - 0.5, np.arange(size), np.arange(size) * 4.0)
        assert abs(int(ramp.image[row, col, 0]) - expected) <= 1


def test_shaded_lambert_lighting_darkens_faces_turned_away(camera):
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=0.2)
    model = Model(mesh.vertices, mesh.faces)
    centre = np.array([0.05, 0.0, 1.2])
    light = Lighting(direction_world=(1.0, -0.5, -0.6))
    shaded = render_shaded(
        [(model, Pose(translation(*centre)))],
        camera,
        lighting=light,
        supersample=1,
        default_color=(200, 100, 50),
    )
    tracking = render_tracking(model, Pose(translation(*centre)), camera, roi=None)
    rows, cols = np.nonzero(tracking.sdf > 2)
    normals = tracking.points_model[rows, cols].astype(np.float64)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    lambert = np.clip(normals @ np.asarray(light.direction_world), 0, None)
    expected = 200 * (light.ambient + light.diffuse * lambert)
    red = shaded.image[rows, cols, 0].astype(np.float64)
    assert np.abs(red - expected).max() < 4
    # Faces turned away from the light show only the ambient term; lit ones are brighter.
    away = lambert == 0
    assert away.sum() > 100 and (~away).sum() > 100
    assert np.all(np.abs(red[away] - 200 * light.ambient) <= 1)
    assert red[lambert > 0.8].min() > red[away].max() + 50
    np.testing.assert_allclose(shaded.image[rows, cols, 1], red / 2, atol=1)
    # A specular highlight adds brightness where the half vector meets the normal.
    shiny = render_shaded(
        [(model, Pose(translation(*centre)))],
        camera,
        lighting=Lighting(direction_world=light.direction_world, specular=0.5),
        supersample=1,
        default_color=(200, 100, 50),
    )
    assert shiny.image[..., 2].astype(int).max() > shaded.image[..., 2].astype(int).max() + 40


def test_shaded_two_objects_occlude(sphere_model, camera):
    near = Pose(translation(0.05, 0.0, 1.0))
    far = Pose(translation(0.2, 0.05, 1.6))
    objects = [(sphere_model, far), (sphere_model, near)]
    shaded = render_shaded(objects, camera)
    near_alone = render_tracking(sphere_model, near, camera, roi=None)
    far_alone = render_tracking(sphere_model, far, camera, roi=None)
    overlap = near_alone.mask & far_alone.mask
    assert overlap.sum() > 500
    assert np.all(shaded.object_ids[near_alone.mask] == 1)
    np.testing.assert_array_equal(shaded.object_ids == 0, far_alone.mask & ~near_alone.mask)
    np.testing.assert_array_equal(shaded.depth, np.minimum(near_alone.depth, far_alone.depth))
    total = shaded.coverage[0] + shaded.coverage[1]
    assert total.max() <= 1 + 1e-6
    assert np.all(shaded.coverage[0][near_alone.sdf > 1.5] == 0)
    # Order of the list does not change the picture (the z-buffer decides).
    swapped = render_shaded(objects[::-1], camera)
    np.testing.assert_array_equal(swapped.image, shaded.image)


def test_shaded_background_grey_and_bad_input(sphere_model, camera):
    background = (np.arange(60 * 90).reshape(60, 90) % 251).astype(np.uint8)
    grey = render_shaded(
        [(sphere_model, Pose(translation(0, 0, 1.5)))], camera, background=background, grey=True
    )
    assert grey.image.shape == (240, 320) and grey.image.dtype == np.uint8
    fitted = fit_background(background, 320, 240)
    assert fitted.shape == (240, 320, 3)
    outside = (grey.object_ids < 0) & (
        render_tracking(sphere_model, Pose(translation(0, 0, 1.5)), camera, roi=None).sdf < -1.5
    )
    np.testing.assert_allclose(grey.image[outside], fitted[..., 0][outside], atol=1)
    empty = render_shaded([], camera, background=fitted)
    np.testing.assert_array_equal(empty.image, fitted)
    assert np.all(empty.object_ids == -1)
    with pytest.raises(InputError, match="supersample"):
        render_shaded([(sphere_model, Pose(np.eye(4)))], camera, supersample=0)
    with pytest.raises(InputError, match="Model, Pose"):
        render_shaded([sphere_model], camera)
    with pytest.raises(ConfigError, match="ambient"):
        Lighting(ambient=-1)
    with pytest.raises(ConfigError, match="direction_world"):
        Lighting(direction_world=(0, 0, 0))
    with pytest.raises(ShapeError, match="background"):
        render_shaded([], camera, background=np.zeros((4, 4, 2), np.uint8))
