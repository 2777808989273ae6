import math

import numpy as np
import pytest
import torch

from mira_common.frames import rotation_angle
from mira_common.views import view_grid
from mira_policy.agent import AgentConfig, MiraAgent, PickChoice, pixel_to_pose, pose_to_pixel, rotation_bin
from mira_policy.inputs import InputConfig, table_depth_m, view_inputs
from mira_policy.models import FCNConfig, PickConfig, TransportConfig


def test_pixel_to_pose_round_trips_through_the_view():
    views = view_grid(k=3)
    rng = np.random.default_rng(0)
    for view in views:
        u, v, depth, angle = rng.uniform(0, 320), rng.uniform(0, 160), rng.uniform(0.3, 0.7), rng.uniform(-3, 3)
        T = pixel_to_pose(view, u, v, depth, angle)
        assert np.allclose(view.point_to_pixel(T[:3, 3]), (u, v, depth), atol=1e-9)
        assert np.allclose(T[:3, 2], view.direction, atol=1e-12)  # tool z = ray direction
        assert np.allclose(pose_to_pixel(view, T), (u, v, depth, angle), atol=1e-9)
        assert rotation_angle(T[:3, :3] @ view.T_base_view[:3, :3].T) == pytest.approx(abs(angle), abs=1e-9)


def test_top_down_pick_pose_points_down_at_the_table():
    top = view_grid()[60]
    u, v, depth = top.point_to_pixel(np.array([0.6, 0.1, 0.0]))
    T = pixel_to_pose(top, u, v, depth)
    assert np.allclose(T[:3, 3], (0.6, 0.1, 0.0), atol=1e-9)
    assert np.allclose(T[:3, 2], (0.0, 0.0, -1.0))


def test_rotation_bin_wraps():
    assert rotation_bin(0.0, 36) == 0
    assert rotation_bin(2 * math.pi - 0.01, 36) == 0
    assert rotation_bin(math.radians(94), 36) == 9
    assert rotation_bin(-math.radians(10), 36) == 35


def test_inputs_put_the_table_centre_at_zero_depth():
    views = view_grid(k=3, width=16, height=8, pixel_size_m=0.05)
    centre = np.array([0.5, 0.0, 0.0])
    depth = np.stack([np.full((8, 16), view.point_to_pixel(centre)[2]) for view in views])
    rgb = np.ones((9, 8, 16, 3))
    x = view_inputs(rgb, depth, views)
    assert x.shape == (9, 5, 8, 16)
    assert np.allclose(x[:, :3].numpy(), 0.5)
    assert np.allclose(x[:, 3].numpy(), 0.0, atol=1e-6)
    assert np.allclose(x[:, 4].numpy(), 0.0, atol=1e-6)  # a surface facing the view is flat
    depth[0, 0, 0] = np.nan  # a ray that hit nothing saturates instead of poisoning the batch
    assert np.isfinite(view_inputs(rgb, depth, views)[0, 3].numpy()).all()


def test_slope_channel_is_the_tangent_of_the_surface_tilt_whichever_way_it_leans():
    views = view_grid(k=1, width=40, height=30, pixel_size_m=0.003125)
    u, v = np.meshgrid(np.arange(40), np.arange(30))
    rgb = np.zeros((1, 30, 40, 3))
    for tilt_deg, direction in ((20.0, (1.0, 0.0)), (35.0, (0.6, -0.8))):
        run = (direction[0] * u + direction[1] * v) * 0.003125
        depth = (0.5 + np.tan(np.radians(tilt_deg)) * run)[None]
        slope = view_inputs(rgb, depth, views)[0, 4].numpy()
        assert np.allclose(slope[4:-4, 4:-4], np.tan(np.radians(tilt_deg)), rtol=1e-3)
    step = np.full((1, 30, 40), 0.5)
    step[0, :, 20:] = 0.3  # a part's edge: saturates instead of dominating the inputs
    assert view_inputs(rgb, step, views)[0, 4].max() == pytest.approx(1.5)


def test_table_relative_inputs_show_the_table_alike_from_every_view_and_the_parts_as_they_are():
    views = view_grid(k=3, width=40, height=30, pixel_size_m=0.005)  # tilts 0, 45 and 64 deg
    table = np.stack([table_depth_m(view, 30, 40, 0.0) for view in views])
    # the table's points lie on z = 0, wherever the view looks from, orthographic or perspective
    perspective = view_grid(k=3, projection="perspective", width=40, height=30, pixel_size_m=0.005)
    for view in [*views, *perspective]:
        depth = table_depth_m(view, 30, 40, 0.0)
        assert np.allclose(view.pixel_to_point(*np.meshgrid(np.arange(40), np.arange(30)), depth)[..., 2], 0.0)
    # a 2 cm high box with a level top in the middle of every view
    depth = table.copy()
    top = np.stack([table_depth_m(view, 30, 40, 0.02) for view in views])
    depth[:, 10:20, 12:28] = top[:, 10:20, 12:28]
    rgb = np.zeros((9, 30, 40, 3))
    centred, relative = view_inputs(rgb, depth, views), view_inputs(rgb, depth, views, InputConfig(table_relative=True))
    tan_tilt = np.array([np.tan(np.arccos(-view.direction[2])) for view in views])
    assert tan_tilt.max() > 1.0  # the grid's corners look at the table from steeper than 45 deg
    # measured from the centre, the table's slope reads each view's tilt; measured from the table, nothing
    assert np.allclose(centred[:, 4, 4:7, 4:9].numpy(), tan_tilt.clip(max=1.5)[:, None, None], atol=1e-3)
    assert np.allclose(relative[:, 4, 4:7, 4:9].numpy(), 0.0)
    assert np.allclose(relative[:, 3, 4:7, 4:9].numpy(), 0.0, atol=1e-5)
    # the box top: its distance from the table along the ray, and the slope it has in the view
    along_ray_m = 0.02 / -np.array([view.direction[2] for view in views])
    assert np.allclose(relative[:, 3, 13:17, 16:24].numpy(), (-along_ray_m / 0.1)[:, None, None], atol=1e-4)
    assert np.allclose(relative[:, 4, 13:17, 16:24].numpy(), tan_tilt.clip(max=1.5)[:, None, None], atol=1e-3)
    depth[0, 0, 0] = np.nan  # a ray that hit nothing: saturated, not table
    x = view_inputs(rgb, depth, views, InputConfig(table_relative=True))
    assert np.isfinite(x.numpy()).all() and x[0, 3, 0, 0] == pytest.approx(5.0)


def test_a_masked_table_reads_zero_in_every_channel_from_every_view():
    views = view_grid(k=3, width=40, height=30, pixel_size_m=0.005)  # tilts 0, 45 and 64 deg
    depth = np.stack([table_depth_m(view, 30, 40, 0.0) for view in views])
    top = np.stack([table_depth_m(view, 30, 40, 0.02) for view in views])
    depth[:, 10:20, 12:28] = top[:, 10:20, 12:28]  # a 2 cm box
    rng = np.random.default_rng(0)
    rgb = rng.uniform(0.0, 1.0, (9, 30, 40, 3))  # a textured table
    config = InputConfig(table_relative=True, pick_relief=True, mask_table=True)
    x = view_inputs(rgb, depth, views, config)
    table = np.ones((30, 40), dtype=bool)
    table[10:20, 12:28] = False
    assert x.shape[1] == 6 and torch.all(x[:, :, torch.from_numpy(table)] == 0.0)
    plain = view_inputs(rgb, depth, views, InputConfig(table_relative=True, pick_relief=True))
    assert torch.equal(x[:, :, 10:20, 12:28], plain[:, :, 10:20, 12:28])  # the box as it was
    assert torch.any(plain[:, :3, torch.from_numpy(table)] != 0.0)  # (unmasked, the texture shows)
    depth[0, 0, 0] = np.nan  # a ray that hit nothing is not table
    assert view_inputs(rgb, depth, views, config)[0, 3, 0, 0] != 0.0
    with pytest.raises(ValueError, match="needs table_relative"):
        InputConfig(mask_table=True)


def test_no_surface_pixels_read_one_grey_whatever_background_the_fit_learnt():
    views = view_grid(k=1, width=40, height=30, pixel_size_m=0.005)
    depth = np.full((1, 30, 40), 0.5)
    depth[0, :, 30:] = np.nan  # past the fitted box's edge: no surface
    rgb = np.full((1, 30, 40, 3), 0.7)
    dark, light = rgb.copy(), rgb.copy()
    dark[0, :, 30:] = 0.22  # the background of an 800-iteration fit
    light[0, :, 30:] = 0.41  # and of a 200-iteration one
    grey = InputConfig(no_surface_rgb=0.5)
    a, b = view_inputs(dark, depth, views, grey), view_inputs(light, depth, views, grey)
    assert torch.equal(a, b) and torch.all(a[0, :3, :, 30:] == 0.0)  # centred mid-grey
    assert torch.allclose(a[0, :3, :, :30], torch.tensor(0.2))  # the surface keeps its colour
    as_rendered = view_inputs(dark, depth, views)  # the default: the render's colour
    assert torch.allclose(as_rendered[0, :3, :, 30:], torch.tensor(0.22 - 0.5))


def test_relief_drops_the_tilt_keeps_the_shapes_and_the_pick_reads_it_in_the_depths_place():
    views = view_grid(k=1, width=80, height=60, pixel_size_m=0.003125)
    u, v = np.meshgrid(np.arange(80), np.arange(60))
    config = InputConfig(table_relative=True, pick_relief=True)
    rgb = np.zeros((1, 60, 80, 3))
    for tilt_deg, direction in ((0.0, (1.0, 0.0)), (40.0, (0.6, -0.8))):
        # a plane tilted toward ``direction`` with a 20 mm square boss standing out toward the view
        depth = 0.5 + np.tan(np.radians(tilt_deg)) * (direction[0] * u + direction[1] * v) * 0.003125
        depth[35:45, 45:55] -= 0.02
        x = view_inputs(rgb, depth[None], views, config)
        assert x.shape[1] == 6 and config.pick_channels == (0, 1, 2, 5, 4)
        assert config.transport_channels == (0, 1, 2, 3, 4)
        rel = x[0, 5].numpy()
        # the plane itself, at any tilt, reads zero (a window's half away from the border and the boss)
        assert np.allclose(rel[8:26, 8:36], 0.0, atol=1e-4)
        assert rel[38:42, 48:52].min() > 0.5  # the boss stands out (units of 2 cm)
        if tilt_deg:  # the table-relative depth of the tilted plane ramps; the relief does not
            assert np.ptp(x[0, 3, 8:26, 8:36].numpy()) > 0.1
    config_6 = AgentConfig(
        pick=PickConfig(FCNConfig(out_channels=1, base_width=4, levels=2, input_channels=config.pick_channels)),
        transport=TransportConfig(
            fcn=FCNConfig(out_channels=4, base_width=4, levels=2, input_channels=config.transport_channels)
        ),
        inputs=config,
    )
    agent = MiraAgent(config_6)
    x = torch.rand(2, 6, 32, 32)
    relief_changed, depth_changed = x.clone(), x.clone()
    relief_changed[:, 5] += 1.0
    depth_changed[:, 3] += 1.0
    assert not torch.equal(agent.pick_logits(x), agent.pick_logits(relief_changed))
    assert torch.equal(agent.pick_logits(x), agent.pick_logits(depth_changed))  # the relief in the depth's place
    assert torch.equal(agent.transport.query(x), agent.transport.query(relief_changed))  # never the relief
    assert not torch.equal(agent.transport.query(x), agent.transport.query(depth_changed))
    with pytest.raises(ValueError, match="reads input channels"):
        AgentConfig(inputs=config)  # default networks would read all six channels


def test_act_returns_poses_of_its_pixel_choices():
    views = view_grid(k=2, width=48, height=24, pixel_size_m=0.02)
    rng = np.random.default_rng(3)
    rgb = rng.random((4, 24, 48, 3))
    depth = 0.5 + 0.05 * rng.random((4, 24, 48))
    cfg = AgentConfig(
        pick=PickConfig(FCNConfig(out_channels=1, base_width=4, levels=2)),
        transport=TransportConfig(FCNConfig(out_channels=4, base_width=4, levels=2), crop_radius_px=4, n_rotations=6),
        fine_pairs=3,
    )
    agent = MiraAgent(cfg)
    action = agent.act(rgb, depth, views)
    p, q = action.pick, action.place
    assert np.allclose(action.T_base_pick, pixel_to_pose(views[p.view_index], p.u, p.v, depth[p.view_index, p.v, p.u]))
    expected = pixel_to_pose(
        views[q.view_index], q.u, q.v, depth[q.view_index, q.v, q.u], 2 * math.pi * q.rotation_bin / 6
    )
    assert np.allclose(action.T_base_place, expected)
    assert set(action.timings_s) == {
        "pick_fcn_argmax",
        "place_query_kernels",
        "place_key_fcn",
        "place_search_coarse",
        "place_search_fine",
    }
    # acting leaves the networks trainable
    agent.pick_net(view_inputs(rgb, depth, views)[:2]).sum().backward()
    assert all(p.grad is not None for p in agent.pick_net.parameters())


def test_place_searched_in_chosen_views_is_the_best_of_those_views():
    views = view_grid(k=2, width=48, height=24, pixel_size_m=0.02)
    rng = np.random.default_rng(5)
    x = view_inputs(rng.random((4, 24, 48, 3)), 0.5 + 0.05 * rng.random((4, 24, 48)), views)
    cfg = AgentConfig(
        pick=PickConfig(FCNConfig(out_channels=1, base_width=4, levels=2)),
        transport=TransportConfig(FCNConfig(out_channels=4, base_width=4, levels=2), crop_radius_px=4, n_rotations=6),
        fine_pairs=1000,  # exhaustive: the answer does not depend on a coarse shortlist
    )
    agent = MiraAgent(cfg).eval()
    pick = PickChoice(0, 20, 10, 0.0)
    for candidates in ([2], [3, 1], [1, 2, 3]):
        chosen, _ = agent.choose_place(x, pick, place_views=candidates)
        # each candidate's full-resolution place values, searched by hand
        values = torch.stack([agent.place_logits_in_view(x, 0, (20, 10), k) for k in candidates])
        j, r, v, u = np.unravel_index(int(values.argmax()), values.shape)
        assert (chosen.view_index, chosen.rotation_bin, chosen.v, chosen.u) == (j, r, v, u)
        assert chosen.value == pytest.approx(float(values.max()), abs=1e-4)
