"""The node's library side: checkpoint round trip with its config, masked choices, scores, value maps."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mira_common.views import coarsened, view_grid
from mira_policy.agent import AgentConfig, MiraAgent
from mira_policy.checkpoints import agent_config_from_dict, agent_config_to_dict, write_run_info
from mira_policy.inference import Policy, heat_map, parabolic_peak_offset, refined_place_peak, upsample_views
from mira_policy.models import FCNConfig, PickConfig, TransportConfig
from mira_policy.synthetic import SyntheticConfig, synthetic_demonstration
from mira_policy.training import save_checkpoint

SMALL = AgentConfig(
    pick=PickConfig(FCNConfig(out_channels=1, base_width=4, levels=2)),
    transport=TransportConfig(FCNConfig(out_channels=4, base_width=4, levels=2), crop_radius_px=4, n_rotations=8),
    fine_pairs=4,
    view_batch=4,
)


def test_agent_config_survives_json():
    assert agent_config_from_dict(agent_config_to_dict(SMALL)) == SMALL
    assert agent_config_from_dict(agent_config_to_dict(AgentConfig())) == AgentConfig()


def test_a_run_with_the_transport_reading_the_relief_is_refused():
    d = agent_config_to_dict(SMALL)
    d["inputs"]["transport_relief"] = False  # run.json of the shipped checkpoint and its peers
    assert agent_config_from_dict(d) == SMALL
    d["inputs"]["transport_relief"] = True
    with pytest.raises(ValueError, match="Transport reading the relief, which this version no longer builds"):
        agent_config_from_dict(d)


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    torch.manual_seed(0)
    agent = MiraAgent(SMALL)
    out = tmp_path_factory.mktemp("ckpt")
    save_checkpoint(out / "last.pt", agent, torch.optim.Adam(agent.parameters()), 7, np.random.default_rng(0))
    write_run_info(out, {"command": "test"}, SMALL)
    loaded = Policy.from_checkpoint(out / "last.pt")
    assert loaded.step == 7 and loaded.agent.config == SMALL
    for a, b in zip(agent.state_dict().values(), loaded.agent.state_dict().values()):
        assert torch.equal(a, b)
    return loaded


def scene(no_surface_fraction: float = 0.0):
    demo = synthetic_demonstration(np.random.default_rng(3), SyntheticConfig())
    depth = demo.depth_m.copy()
    if no_surface_fraction:
        mask = np.random.default_rng(1).random(depth.shape) < no_surface_fraction
        depth[mask] = np.nan
    return (demo.rgb * 255).astype(np.uint8), depth, demo.views


def test_pick_and_place_answers_are_consistent_and_avoid_pixels_without_surface(policy):
    rgb, depth, views = scene(no_surface_fraction=0.6)
    prepared = policy.prepare(rgb, depth, views)
    pick = policy.pick(prepared)
    assert np.isfinite(depth[pick.view_index, pick.v, pick.u])
    assert 0.0 < pick.score <= 1.0 and pick.value_map.shape == depth.shape[1:]
    assert np.isnan(pick.value_map[~np.isfinite(depth[pick.view_index])]).all()
    assert np.nanmax(pick.value_map) == pytest.approx(pick.value)
    point = views[pick.view_index].pixel_to_point(pick.u, pick.v, float(depth[pick.view_index, pick.v, pick.u]))
    assert np.allclose(pick.T_base_tip[:3, 3], point)
    assert np.allclose(pick.T_base_tip[:3, 2], views[pick.view_index].direction)  # tip z along the rays
    place = policy.place(prepared, pick.view_index, pick.u, pick.v)
    assert np.isfinite(depth[place.view_index, place.v, place.u]) and 0.0 < place.score <= 1.0
    assert 0 <= place.rotation_bin < 8 and place.angle_rad == pytest.approx(2 * np.pi * place.rotation_bin / 8)
    R_view_tip = views[place.view_index].T_base_view[:3, :3].T @ place.T_base_tip[:3, :3]
    assert np.arctan2(R_view_tip[1, 0], R_view_tip[0, 0]) % (2 * np.pi) == pytest.approx(place.angle_rad % (2 * np.pi))
    assert np.nanmax(place.value_map) == pytest.approx(place.value, rel=1e-5)


def test_bad_pick_pixel_and_surfaceless_views_are_refused(policy):
    rgb, depth, views = scene()
    prepared = policy.prepare(rgb, depth, views)
    with pytest.raises(ValueError, match="outside"):
        policy.place(prepared, len(views), 0, 0)
    with pytest.raises(ValueError, match="outside"):
        policy.place(prepared, 0, depth.shape[2], 0)
    with pytest.raises(ValueError, match="no rendered view"):
        policy.pick(policy.prepare(rgb, np.full_like(depth, np.nan), views))


def test_place_peak_is_refined_between_rotation_bins_and_pixels():
    # a smooth peak at rotation 2.3 of 8 (wrapping), row 4.8, column 6.25
    r = torch.arange(8.0)[:, None, None]
    v, u = torch.arange(10.0)[None, :, None], torch.arange(12.0)[None, None, :]
    turn = torch.remainder(r - 2.3 + 4.0, 8.0) - 4.0
    logits = -(turn**2) - 0.5 * (v - 4.8) ** 2 - 0.3 * (u - 6.25) ** 2
    assert refined_place_peak(logits, 2, 5, 6) == pytest.approx((2.3, 4.8, 6.25))
    # the peak's bin wraps: 7.6 of 8 is between the last bin and the first
    wrapped = -((torch.remainder(r - 7.6 + 4.0, 8.0) - 4.0) ** 2) + 0.0 * v + 0.0 * u
    assert refined_place_peak(wrapped, 0, 5, 6)[0] == pytest.approx(-0.4)
    # no peak (flat or at the image edge): no offset
    assert parabolic_peak_offset(1.0, 1.0, 1.0) == 0.0
    assert refined_place_peak(logits, 2, 0, 0)[1:] == (0.0, 0.0)


def test_refined_place_turns_the_tool_between_bins(policy):
    rgb, depth, views = scene()
    prepared = policy.prepare(rgb, depth, views)
    pick = policy.pick(prepared)
    coarse = policy.place(prepared, pick.view_index, pick.u, pick.v)
    refining = Policy(policy.agent, refine_place=True)
    fine = refining.place(prepared, pick.view_index, pick.u, pick.v)
    assert (fine.view_index, fine.u, fine.v, fine.rotation_bin) == (
        coarse.view_index,
        coarse.u,
        coarse.v,
        coarse.rotation_bin,
    )
    half_bin = np.pi / 8
    assert abs(fine.angle_rad - coarse.angle_rad) <= half_bin + 1e-9
    R_view_tip = views[fine.view_index].T_base_view[:3, :3].T @ fine.T_base_tip[:3, :3]
    assert np.arctan2(R_view_tip[1, 0], R_view_tip[0, 0]) % (2 * np.pi) == pytest.approx(fine.angle_rad % (2 * np.pi))
    assert np.linalg.norm(fine.T_base_tip[:3, 3] - coarse.T_base_tip[:3, 3]) <= 0.75 * views[0].pixel_size_m


def test_heat_map_colours_values_and_blacks_out_missing_ones():
    values = np.tile(np.linspace(0.0, 1.0, 20, dtype=np.float32), (10, 1))
    values[:, 0] = np.nan
    image = heat_map(values)
    assert image.shape == (10, 20, 3) and image.dtype == np.uint8
    assert (image[:, 0] == 0).all()
    assert image[5, -1, 0] > image[5, -1, 2] and image[5, 1, 2] > image[5, 1, 0]  # high red, low blue


def test_coarse_views_upsample_onto_the_full_grid():
    rgb = np.arange(2 * 3 * 4 * 3, dtype=np.uint8).reshape(2, 3, 4, 3) * 2
    depth = np.arange(2 * 3 * 4, dtype=np.float32).reshape(2, 3, 4)
    depth[1, 1, 2] = np.nan
    full_rgb, full_depth = upsample_views(rgb, depth, 2)
    assert full_rgb.shape == (2, 6, 8, 3) and full_depth.shape == (2, 6, 8)
    assert np.array_equal(full_rgb[:, ::2, ::2], rgb) and np.array_equal(full_depth[:, ::2, ::2], depth, equal_nan=True)
    mid = (rgb[0, 0, 0].astype(float) + rgb[0, 0, 1]) / 2  # between coarse pixels: linear
    assert np.allclose(full_rgb[0, 0, 1], np.round(mid))
    assert full_depth[0, 1, 3] == depth[0, 0, 1]  # depth: the coarse pixel at or before
    assert np.isnan(full_depth[1, 2:4, 4:6]).all()  # no surface stays no surface
    views = view_grid(k=2, width=8, height=6, pixel_size_m=0.01)
    coarse = coarsened(views[1], 2)
    for u, v in ((0, 0), (3, 2)):  # coarse pixel (u, v) sees what full pixel (2u, 2v) sees
        assert np.allclose(coarse.pixel_to_point(u, v, 0.3), views[1].pixel_to_point(2 * u, 2 * v, 0.3))
    with pytest.raises(ValueError):
        coarsened(views[0], 4)  # 6 rows do not split in 4


def coarse_prepared(policy, rgb, depth, views, calls: list):
    """The scene's views as coarse renders (every second pixel), with the full ones to render on demand."""

    def render_full(indices):
        calls.append(list(indices))
        return rgb[indices], depth[indices]

    return policy.prepare_coarse(rgb[:, ::2, ::2], depth[:, ::2, ::2], views, 2, render_full)


def test_a_search_on_coarse_views_answers_from_full_renders_of_the_views_that_can_win(policy):
    rgb, depth, views = scene(no_surface_fraction=0.3)
    exhaustive = policy.pick(policy.prepare(rgb, depth, views))
    calls: list = []
    every = Policy(policy.agent, pick_fine_views=len(views))  # every view rendered again: the same answer
    prepared = coarse_prepared(every, rgb, depth, views, calls)
    pick = every.pick(prepared)
    assert (pick.view_index, pick.u, pick.v) == (exhaustive.view_index, exhaustive.u, exhaustive.v)
    assert np.allclose(pick.T_base_tip, exhaustive.T_base_tip)
    assert sorted(calls[0]) == list(range(len(views))) and prepared.full_resolution.all()
    # one view rendered again: the coarse values' best view, and its pixel read at full resolution
    calls.clear()
    one = Policy(policy.agent, pick_fine_views=1)
    prepared = coarse_prepared(one, rgb, depth, views, calls)
    coarse_logits = one.agent.pick_logits(prepared.x)
    coarse_best = int(
        torch.where(torch.from_numpy(prepared.valid), coarse_logits, -torch.inf).flatten(1).amax(1).argmax()
    )
    pick = one.pick(prepared)
    assert calls == [[coarse_best]] and pick.view_index == coarse_best
    assert np.isfinite(depth[pick.view_index, pick.v, pick.u])
    assert np.array_equal(prepared.rgb[coarse_best], rgb[coarse_best])
    # the place renders what it reads at full resolution, once, and agrees with the exhaustive search
    place = one.place(prepared, pick.view_index, pick.u, pick.v)
    exhaustive_place = one.place(one.prepare(rgb, depth, views), pick.view_index, pick.u, pick.v)
    assert (place.view_index, place.u, place.v, place.rotation_bin) == (
        exhaustive_place.view_index,
        exhaustive_place.u,
        exhaustive_place.v,
        exhaustive_place.rotation_bin,
    )
    assert sum(len(c) for c in calls) == len(views)  # no view rendered twice
