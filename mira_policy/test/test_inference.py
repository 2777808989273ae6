"""The node's library side: checkpoint round trip with its config, masked choices, scores, value maps."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mira_policy.agent import AgentConfig, MiraAgent
from mira_policy.checkpoints import agent_config_from_dict, agent_config_to_dict, write_run_info
from mira_policy.inference import Policy, heat_map, parabolic_peak_offset, refined_place_peak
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
