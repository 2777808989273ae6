"""Rays, volume rendering and depth on analytic fields (fast, CPU)."""

import numpy as np
import pytest
import torch

from mira_common.camera import CameraIntrinsics
from mira_common.frames import look_at_rotation, make_transform
from mira_common.views import orthographic_view, perspective_view
from mira_perception.nerf import Box, FieldConfig, OccupancyGrid, RadianceField, Scene
from mira_perception.nerf.rays import RayBundle, intersect_box, orthographic_rays, perspective_rays

SURFACE_Z_M = 0.05


def test_orthographic_rays_are_parallel_and_start_on_the_view_plane():
    view = orthographic_view(np.deg2rad(20), np.deg2rad(-30), width=40, height=20)
    rays = orthographic_rays(view)
    d = view.T_base_view[:3, 2]
    assert torch.allclose(rays.directions, torch.tensor(d, dtype=torch.float32).expand(len(rays), 3), atol=1e-6)
    offsets = rays.origins.double().numpy() - view.T_base_view[:3, 3]
    assert np.abs(offsets @ d).max() < 1e-6
    # Pixel (u, v) = (3, 5) is row 5, column 3 and lands where OrthographicView says.
    o = rays.origins[5 * view.width + 3].double().numpy()
    assert np.allclose(o, view.pixel_to_point(3, 5, 0.0), atol=1e-6)


def test_perspective_rays_reproject_to_their_pixels():
    k = CameraIntrinsics(64, 48, 50.0, 52.0, 31.0, 23.5)
    eye = np.array([0.3, -0.2, 0.5])
    T = make_transform(look_at_rotation(eye, (0.5, 0.0, 0.0)), eye)
    rays = perspective_rays(T, k)
    pts = rays.origins.double().numpy() + 0.7 * rays.directions.double().numpy()
    cam = (pts - T[:3, 3]) @ T[:3, :3]
    assert np.allclose(cam[:, 2], 0.7, atol=1e-5)  # t is z-depth
    uv = k.project(cam)
    u, v = np.meshgrid(np.arange(k.width), np.arange(k.height))
    assert np.allclose(uv, np.column_stack([u.ravel(), v.ravel()]), atol=1e-3)


def test_box_intersection():
    rays = RayBundle(
        torch.tensor([[0.5, 0.0, 1.0], [0.5, 0.0, 1.0], [2.0, 0.0, 1.0]]),
        torch.tensor([[0.0, 0.0, -1.0], [0.0, 0.0, -2.0], [0.0, 0.0, -1.0]]),
        torch.zeros(3),
        torch.full((3,), 10.0),
    )
    t0, t1 = intersect_box(rays, Box())
    assert torch.allclose(t0[:2], torch.tensor([0.78, 0.39])) and torch.allclose(t1[:2], torch.tensor([1.02, 0.51]))
    assert t1[2] <= t0[2]  # misses


def _slab_field() -> RadianceField:
    """Opaque below z = SURFACE_Z_M (between grid points 35 and 36 of a 2 mm grid), empty above;
    colour varies with x and y so images have content."""
    field = RadianceField(FieldConfig(), voxel_size_m=0.002, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        for p in [*field.density_planes, *field.color_planes]:
            p.zero_()
        for line in [*field.density_lines, *field.color_lines]:
            line.zero_()
        field.density_planes[0][0, 0] = 1.0  # xy plane x z line
        # By index, not by comparing float32 grid coordinates with SURFACE_Z_M (rounding flips point 35).
        k = torch.arange(field.density_lines[0].shape[2])
        k_surface = round((SURFACE_Z_M - field.box.lo[2]) / 0.002)
        field.density_lines[0][0, 0, :, 0] = torch.where(k <= k_surface, 40.0, -40.0)
        g = torch.Generator().manual_seed(1)
        field.color_planes[0].copy_(torch.randn(field.color_planes[0].shape, generator=g) * 3.0)
        field.color_lines[0].fill_(1.0)
    return field


def _scene(field: RadianceField) -> Scene:
    occ = OccupancyGrid(field.box, 0.008)
    occ.update(field.density_on_grid, 0.001, 1e-2)
    return Scene(field, occ, step_per_voxel=0.5)  # 1 mm steps: the expected depth is not interpolated


def test_density_on_grid_matches_pointwise_density():
    field = _slab_field()
    grid = field.density_on_grid((6, 10, 16))
    lo, size = np.array(field.box.lo), field.box.size
    idx = np.array([[1, 2, 3], [5, 9, 0], [3, 4, 4], [0, 0, 15]])
    pts = lo + (idx + 0.5) / np.array([6, 10, 16]) * size
    pointwise = field.density(torch.tensor(pts, dtype=torch.float32))
    assert torch.allclose(grid[tuple(idx.T)], pointwise, rtol=1e-4, atol=1e-3)


@pytest.mark.parametrize("estimator", ["median", "expected"])
def test_depth_of_a_plane(estimator):
    scene = _scene(_slab_field())
    # The surface is where the interpolated density rises, within one 2 mm voxel above z = 0.05.
    view = orthographic_view(0.0, 0.0, width=32, height=16, pixel_size_m=0.01, standoff_m=0.5)
    r = scene.render_orthographic([view], depth=estimator)
    assert r.mask.all()
    surface_depth = 0.5 - SURFACE_Z_M
    assert np.abs(r.depth_m - (surface_depth - 0.001)).max() < 0.0015
    # Tilted: depth along the ray is the slant distance to the plane.
    tilt = np.deg2rad(30)
    view_t = orthographic_view(tilt, 0.0, width=32, height=16, pixel_size_m=0.005, standoff_m=0.5)
    r_t = scene.render_orthographic([view_t], depth=estimator)
    rays = orthographic_rays(view_t)
    o_z, d_z = rays.origins[:, 2].double().numpy(), rays.directions[:, 2].double().numpy()
    expected = ((SURFACE_Z_M + 0.001 - o_z) / d_z).reshape(r_t.depth_m.shape)
    # Renders use the density baked at 2 mm cells (nearest): a slanted ray sees the surface step
    # by up to half a cell more.
    assert r_t.mask.all() and np.abs(r_t.depth_m - expected).max() < 0.0015 / np.cos(tilt) + 0.001
    # Perspective camera looking straight down from 0.4 m: z-depth is uniform.
    k = CameraIntrinsics(32, 24, 30.0, 30.0, 15.5, 11.5)
    eye = np.array([0.5, 0.0, 0.4])
    T = make_transform(look_at_rotation(eye, (0.5, 0.0, 0.0), up_hint=(1.0, 0.0, 0.0)), eye)
    rp = scene.render_perspective(T, k, depth=estimator)
    assert np.abs(rp.depth_m - (0.4 - SURFACE_Z_M - 0.001)).max() < 0.0015


def test_empty_space_has_nan_depth_and_no_mask():
    field = _slab_field()
    scene = _scene(field)
    # A view whose rays run parallel to the table above it meets nothing.
    R = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # d = +x
    from mira_common.views import OrthographicView

    view = OrthographicView(make_transform(R, (0.0, 0.0, 0.2)), width=16, height=8, pixel_size_m=0.005)
    r = scene.render_orthographic([view])
    assert not r.mask.any() and np.isnan(r.depth_m).all()


def test_orthographic_shift_moves_the_image_by_whole_pixels():
    scene = _scene(_slab_field())
    base = orthographic_view(np.deg2rad(10), np.deg2rad(-15), width=48, height=32, pixel_size_m=0.004)
    du, dv = 3, 2
    T = base.T_base_view.copy()
    T[:3, 3] += base.pixel_size_m * (du * T[:3, 0] + dv * T[:3, 1])  # same rays as cx, cy moved by -du, -dv
    from dataclasses import replace

    shifted = replace(base, T_base_view=T)
    r = scene.render_orthographic([base, shifted])
    a, b = r.rgb[0], r.rgb[1]
    assert a.std() > 0.05  # the image has content
    assert np.abs(b[:-dv, :-du] - a[dv:, du:]).max() < 2e-3
    assert np.abs(r.depth_m[1][:-dv, :-du] - r.depth_m[0][dv:, du:]).max() < 1e-4


def _add_haze(field: RadianceField, haze_line: float) -> None:
    """A faint, uniform haze above the slab (about 3.7 /m for haze_line 2)."""
    with torch.no_grad():
        k = torch.arange(field.density_lines[0].shape[2])
        k_surface = round((SURFACE_Z_M - field.box.lo[2]) / 0.002)
        field.density_lines[0][0, 0, :, 0] = torch.where(k <= k_surface, 40.0, haze_line)


def test_haze_is_dropped_for_rendering_and_the_surface_kept():
    # A fit keeps faint cells occupied (its pruning is relative to the mean opacity); rendering
    # with haze_opacity must march only the opaque cells and show what a haze-free field shows.
    hazy = _slab_field()
    view = orthographic_view(np.deg2rad(15), 0.0, width=32, height=16, pixel_size_m=0.01, standoff_m=0.5)
    clean = _scene(hazy).render_orthographic([view])  # before the haze is added
    _add_haze(hazy, 2.0)
    occ = OccupancyGrid(hazy.box, 0.008)
    occ.update(hazy.density_on_grid, 0.001, 1e-4, relative=False)
    assert occ.fraction == 1.0  # every hazy cell kept, as in a fit
    kept = Scene(hazy, occ, step_per_voxel=0.5)
    dropped = Scene(hazy, occ, step_per_voxel=0.5, haze_opacity=0.01)
    with_haze, without = kept.render_orthographic([view]), dropped.render_orthographic([view])
    assert kept.render_occupancy().fraction == 1.0
    assert dropped.render_occupancy().fraction < 0.35  # the slab's cells (and the one above it)
    assert occ.fraction == 1.0  # the fit's own grid is left as it was
    # Haze inside the kept cells (just above the surface) stays: closer to the clean render, not equal.
    tint_kept, tint_dropped = (float(np.abs(r.rgb - clean.rgb).mean()) for r in (with_haze, without))
    assert tint_kept > 0.06 and tint_dropped < 0.5 * tint_kept, (tint_kept, tint_dropped)
    assert without.mask.all() and np.abs(without.depth_m - clean.depth_m).max() < 0.004


def test_a_perspective_view_unprojects_the_nerf_perspective_depth_onto_the_surface():
    # The perspective ablation renders PerspectiveViews through the NeRF's pinhole renderer and
    # turns (pixel, depth) back into points with the view's own geometry: the two must agree.
    scene = _scene(_slab_field())
    view = perspective_view(np.deg2rad(20), np.deg2rad(-15), width=40, height=20, pixel_size_m=0.01, standoff_m=0.5)
    k = CameraIntrinsics(view.width, view.height, view.fx, view.fx, view.cx, view.cy)
    r = scene.render_perspective(view.T_base_view, k, near_m=0.05, far_m=1.0)
    assert r.mask.all()
    for v, u in [(0, 0), (10, 20), (19, 39), (5, 33)]:
        point = view.pixel_to_point(u, v, float(r.depth_m[0, v, u]))
        assert point[2] == pytest.approx(SURFACE_Z_M + 0.001, abs=0.0015)  # on the slab's surface
        assert view.point_to_pixel(point)[:2] == pytest.approx((u, v), abs=1e-6)
    # Framed like the orthographic view of the same pose: the workspace centre sits mid-image
    # and a pixel there spans pixel_size_m at the standoff.
    centre = view.point_to_pixel(np.array([0.5, 0.0, 0.0]))
    assert centre == pytest.approx((view.cx, view.cy, 0.5))
    ortho = orthographic_view(np.deg2rad(20), np.deg2rad(-15), width=40, height=20, pixel_size_m=0.01, standoff_m=0.5)
    assert np.allclose(view.T_base_view, ortho.T_base_view)
    step = view.pixel_to_point(view.cx + 1, view.cy, 0.5) - view.pixel_to_point(view.cx, view.cy, 0.5)
    assert np.linalg.norm(step) == pytest.approx(0.01)


def test_a_lookup_split_over_threads_gives_the_single_lookup_and_its_gradients():
    from mira_perception.nerf.field import lookup_bilinear

    g = torch.Generator().manual_seed(3)
    table = torch.randn(1, 5, 40, 30, generator=g, requires_grad=True)
    coords = torch.rand(7001, 2, generator=g) * 2.4 - 1.2  # not a multiple of 3, some outside (border)
    weights = torch.randn(5, 7001, generator=g)
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(3)  # three parts of 2334 points: the split and its padding run
        split = lookup_bilinear(table, coords)
        (split * weights).sum().backward()
        split_grad = table.grad.clone()
    finally:
        torch.set_num_threads(threads)
    table.grad = None
    single = torch.nn.functional.grid_sample(
        table, coords.view(1, 1, -1, 2), mode="bilinear", padding_mode="border", align_corners=True
    ).view(5, -1)
    (single * weights).sum().backward()
    assert split.shape == (5, 7001)
    assert torch.allclose(split, single, atol=1e-6)
    assert torch.allclose(split_grad, table.grad, atol=1e-4)


def test_kept_samples_lie_at_the_front_of_their_rows_in_order_and_composite_as_in_place():
    from mira_perception.nerf.rendering import composite
    from mira_perception.nerf.sampler import RaySamples, sample_rays

    field = _slab_field()
    occ = OccupancyGrid(field.box, 0.008)
    g = torch.Generator().manual_seed(4)
    occ.occupied = torch.rand(occ.shape, generator=g) < 0.3  # holes along every ray
    occ.bounds = occ.occupied_bounds()
    view = orthographic_view(np.deg2rad(25), np.deg2rad(-20), width=24, height=12, pixel_size_m=0.02)
    rays = orthographic_rays(view)
    step_m = 0.004
    packed = sample_rays(rays, field.box, occ, step_m)
    counts = packed.mask.sum(dim=1)
    assert torch.equal(packed.mask, torch.arange(packed.s.shape[1])[None, :] < counts[:, None])
    # The same samples in place: every step from the box entry, the empty ones masked out.
    norm = rays.directions.norm(dim=1)
    unit = rays.directions / norm[:, None]
    t_enter, t_exit = intersect_box(rays, occ.bounds)
    s_enter, s_exit = t_enter * norm, t_exit * norm
    k = int(torch.ceil((s_exit - s_enter).clamp(min=0).max() / step_m))
    s = s_enter[:, None] + (torch.arange(k)[None, :] + 0.5) * step_m
    pts = rays.origins[:, None, :] + s[..., None] * unit[:, None, :]
    in_place_mask = (s < s_exit[:, None]) & occ.query(pts)
    assert k > packed.s.shape[1] == int(counts.max())  # rows as long as the longest kept run
    assert torch.equal(counts, in_place_mask.sum(dim=1))
    assert torch.allclose(packed.s[packed.mask], s[in_place_mask])
    assert torch.allclose(packed.points, pts[in_place_mask], atol=1e-6)
    in_place = RaySamples(s, in_place_mask, pts[in_place_mask], step_m, unit, norm)
    with torch.no_grad():
        sigma, rgb = field.density(packed.points), field.color(packed.points)
        a = composite(field, packed, sigma, rgb)
        b = composite(field, in_place, sigma, rgb)
    assert a.opacity.max() > 0.99  # the rays reach the slab
    assert torch.allclose(a.rgb, b.rgb, atol=1e-6) and torch.allclose(a.opacity, b.opacity, atol=1e-6)
    assert torch.allclose(a.depth_median, b.depth_median, equal_nan=True, atol=1e-6)
    assert torch.allclose(a.depth_expected, b.depth_expected, equal_nan=True, atol=1e-6)


def test_occupancy_along_rays_is_that_of_the_points_inside_the_grid():
    box = Box()
    occ = OccupancyGrid(box, 0.008)
    g = torch.Generator().manual_seed(5)
    occ.occupied = torch.rand(occ.shape, generator=g) < 0.4
    lo, hi = torch.tensor(box.lo, dtype=torch.float32), torch.tensor(box.hi, dtype=torch.float32)
    origins = lo + torch.rand(64, 3, generator=g) * (hi - lo)
    unit = torch.nn.functional.normalize(torch.randn(64, 3, generator=g), dim=1)
    s = torch.rand(64, 50, generator=g) * 0.3
    pts = origins[:, None, :] + s[..., None] * unit[:, None, :]
    inside = ((pts > lo + 1e-5) & (pts < hi - 1e-5)).all(dim=-1)
    along = occ.query_along_rays(origins, unit, s)
    assert inside.float().mean() > 0.3 and along[inside].float().mean() > 0.3
    assert torch.equal(along[inside], occ.query(pts)[inside])
