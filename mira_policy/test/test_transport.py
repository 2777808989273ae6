import math

import pytest
import torch
import torch.nn.functional as F

from mira_policy.models import FCNConfig, TransportConfig, TransportNet, fft_correlate, rotated_crops
from mira_policy.models.fcn import FCN


def small_transport(**kw) -> TransportNet:
    cfg = TransportConfig(FCNConfig(out_channels=4, base_width=4, levels=2), crop_radius_px=4, n_rotations=6, **kw)
    return TransportNet(cfg)


def test_fft_correlation_equals_conv2d():
    g = torch.Generator().manual_seed(0)
    f = torch.randn(3, 5, 21, 34, generator=g)
    k = torch.randn(7, 5, 9, 9, generator=g)
    ref = F.conv2d(f, k, padding=4)
    assert torch.allclose(fft_correlate(f, k), ref, atol=1e-3 * ref.abs().max().item())


def test_rotated_crop_turns_from_u_toward_v():
    x = torch.zeros(1, 1, 21, 21)
    x[0, 0, 10, 10:15] = 1.0  # bar from the centre along +u
    crops = rotated_crops(x, (10.0, 10.0), 5, 4)
    assert (crops[0, 0, 5, 5:10] > 0.5).all()
    assert (crops[1, 0, 5:10, 5] > 0.5).all()  # 90 deg: along +v
    assert (crops[2, 0, 5, 1:6] > 0.5).all()  # 180 deg: along -u
    assert (crops[0, 0, 0, 0] == 0).all()  # outside the disc


def test_output_depends_on_pick_location():
    torch.manual_seed(0)
    net = small_transport()
    pick_view = torch.randn(1, 5, 24, 40)
    place_views = torch.randn(3, 5, 24, 40)
    with torch.no_grad():
        a = net(pick_view, (10, 8), place_views)
        b = net(pick_view, (30, 15), place_views)
    assert a.shape == (3, 6, 24, 40)
    assert (a - b).abs().max() > 1e-3 * a.abs().max()


@pytest.mark.parametrize("coarse_networks", [False, True])
def test_exhaustive_search_matches_argmax_and_coarse_pass_matches_pooled_logits(coarse_networks: bool):
    torch.manual_seed(1)
    net = small_transport(coarse_factor=2, coarse_networks=coarse_networks).eval()
    pick_view = torch.randn(1, 5, 24, 40)
    place_views = torch.randn(5, 5, 24, 40)
    with torch.no_grad():
        logits = net(pick_view, (12, 9), place_views)
        q = net.query(pick_view)
        kf, kc = net.kernels(q, (12, 9)), net.kernels(net.coarse_query_net(pick_view), (12, 9), coarse=True)
        keys = net.key(place_views)
        coarse_keys = net.coarse_key_net(place_views) if coarse_networks else None
        choice = net.search(kf, kc, keys, fine_pairs=5 * 6, view_batch=2, coarse_key_features=coarse_keys)
        flat = int(logits.flatten().argmax())
        assert (choice.view_index, choice.rotation_bin, choice.v, choice.u) == (
            flat // (6 * 24 * 40),
            flat // (24 * 40) % 6,
            flat // 40 % 24,
            flat % 40,
        )
        assert math.isclose(choice.value, float(logits.max()), rel_tol=1e-4)
        assert math.isclose(choice.angle_rad, 2 * math.pi * choice.rotation_bin / 6)
        # the coarse pass is the same correlation on pooled features
        coarse = net(pick_view, (12, 9), place_views, coarse=True)
        assert coarse.shape == (5, 6, 12, 20)
        # searching only the best coarse pair still returns a valid choice within that pair
        one = net.search(kf, kc, keys, fine_pairs=1, coarse_key_features=coarse_keys)
        best_pair = int(coarse.flatten(-2).amax(-1).flatten().argmax())
        assert (one.view_index, one.rotation_bin) == divmod(best_pair, 6)
        # the views ranked by their best coarse value: the agent searches every rotation of the first
        ranked = net.best_coarse_views(kc, keys if coarse_keys is None else coarse_keys, 5, view_batch=2)
        assert ranked == torch.argsort(coarse.flatten(1).amax(1), descending=True).tolist()
        best_view = ranked[0]
        in_view = net.search(kf, kc, keys[best_view : best_view + 1], fine_pairs=6, view_batch=2)
        r, rest = divmod(int(logits[best_view].flatten().argmax()), 24 * 40)
        assert (in_view.rotation_bin, in_view.v, in_view.u) == (r, rest // 40, rest % 40)
        if coarse_networks:  # the coarse pass is the coarse networks' alone
            shared = TransportNet(net.config)
            shared.load_state_dict(net.state_dict())
            shared.coarse_query, shared.coarse_key = shared.query, shared.key
            assert not torch.allclose(shared(pick_view, (12, 9), place_views, coarse=True), coarse)
            assert torch.equal(shared(pick_view, (12, 9), place_views), logits)


def test_fcn_keeps_any_input_size():
    net = FCN(FCNConfig(out_channels=3, base_width=4, levels=3))
    assert net(torch.randn(2, 5, 23, 37)).shape == (2, 3, 23, 37)


def test_agent_with_coarse_networks_places_in_the_best_coarse_view_at_its_full_resolution_argmax():
    from mira_policy.agent import AgentConfig, MiraAgent, PickChoice
    from mira_policy.models import PickConfig

    torch.manual_seed(3)
    fcn = FCNConfig(out_channels=4, base_width=4, levels=2)
    transport = TransportConfig(fcn, crop_radius_px=4, n_rotations=6, coarse_factor=2, coarse_networks=True)
    agent = MiraAgent(AgentConfig(PickConfig(FCNConfig(out_channels=1, base_width=4, levels=2)), transport)).eval()
    x = torch.randn(6, 5, 24, 40)
    pick = PickChoice(2, 12, 9, 0.0)
    with torch.no_grad():
        choice, _ = agent.choose_place(x, pick)
        tr = agent.transport
        coarse = tr(x[2:3], (12, 9), x, coarse=True)
        best_view = int(coarse.flatten(1).amax(1).argmax())
        logits = tr(x[2:3], (12, 9), x[best_view : best_view + 1])[0]
    r, rest = divmod(int(logits.flatten().argmax()), 24 * 40)
    assert (choice.view_index, choice.rotation_bin, choice.v, choice.u) == (best_view, r, rest // 40, rest % 40)
    assert math.isclose(choice.value, float(logits.max()), rel_tol=1e-4)
