import numpy as np
import pytest
import torch

from mira_policy.dataset import DemoDataset, Demonstration, InMemoryEpisodes, PixelLabel
from mira_policy.synthetic import SyntheticConfig, synthetic_demonstration


def test_example_batches_the_positive_view_first_with_distinct_negatives():
    cfg = SyntheticConfig(grid_k=3)
    demo = synthetic_demonstration(np.random.default_rng(0), cfg, pick_view=4, place_view=7, rotation_bin=3)
    ds = DemoDataset(InMemoryEpisodes([demo]), n_negatives=3)
    x = ds.inputs(0)
    ex = ds.example(0, np.random.default_rng(1))
    pick_views, place_views = ex.source_views
    assert pick_views[0] == 4 and place_views[0] == 7
    assert len(set(pick_views)) == 4 and len(set(place_views)) == 4
    assert torch.equal(ex.pick_inputs, x[list(pick_views)])
    assert torch.equal(ex.place_inputs, x[list(place_views)])
    assert torch.equal(ex.pick_view_input[0], x[4])
    assert ex.pick_label == PixelLabel(0, demo.pick.u, demo.pick.v)
    assert ex.place_label == PixelLabel(0, demo.place.u, demo.place.v, 3)
    assert ex.pick_uv == (demo.pick.u, demo.pick.v)


def test_the_place_can_see_more_negative_views_than_the_pick():
    demo = synthetic_demonstration(
        np.random.default_rng(0), SyntheticConfig(grid_k=3), pick_view=4, place_view=7, rotation_bin=3
    )
    ds = DemoDataset(InMemoryEpisodes([demo]), n_negatives=2, n_place_negatives=6)
    pick_views, place_views = ds.example(0, np.random.default_rng(1)).source_views
    assert len(pick_views) == 3 and len(set(place_views)) == 7 and place_views[0] == 7


def test_synthetic_labels_sit_on_the_drawn_part_and_goal():
    demo = synthetic_demonstration(np.random.default_rng(2))
    p, q = demo.pick, demo.place
    assert demo.rgb[p.view_index, p.v, p.u, 0] > 0.9 and demo.rgb[p.view_index, p.v, p.u, 1] < 0.2  # red part
    assert demo.rgb[q.view_index, q.v, q.u, 1] > 0.8  # green goal
    # the aligned view shows the part longer than the others
    red = (demo.rgb[..., 0] > 0.9) & (demo.rgb[..., 1] < 0.2)
    counts = red.reshape(red.shape[0], -1).sum(1)
    assert counts.argmax() == p.view_index


def test_demonstration_rejects_labels_outside_the_views():
    demo = synthetic_demonstration(np.random.default_rng(0))
    with pytest.raises(ValueError):
        Demonstration(demo.rgb, demo.depth_m, demo.views, PixelLabel(0, 64, 0), demo.place)


def test_negatives_skip_near_positive_views_and_draw_from_the_hard_ones():
    cfg = SyntheticConfig(grid_k=3)  # 3 x 3 views over +-45 deg: 45 deg apart
    demo = synthetic_demonstration(np.random.default_rng(0), cfg, pick_view=4, place_view=0, rotation_bin=3)
    ds = DemoDataset(InMemoryEpisodes([demo]), n_negatives=3, near_positive_rad=np.radians(50), n_hard_negatives=2)
    # the centre view's four edge neighbours are 45 deg away, its corners ~63 deg
    assert ds.negative_candidates(0, "pick") == [0, 2, 6, 8]
    assert 1 not in ds.negative_candidates(0, "place") and 3 not in ds.negative_candidates(0, "place")
    ds.set_hard_views(0, pick=[8, 4, 6], place=[8])  # the positive (4) is never a negative
    rng = np.random.default_rng(3)
    for _ in range(20):
        pick_views, place_views = ds.example(0, rng).source_views
        assert pick_views[0] == 4 and set(pick_views[1:3]) == {6, 8}
        assert len(set(pick_views)) == 4 and set(pick_views[1:]) <= {0, 2, 6, 8}
        assert place_views[0] == 0 and place_views[1] == 8 and len(set(place_views)) == 4


def test_the_place_draws_its_own_number_of_hard_negatives():
    cfg = SyntheticConfig(grid_k=3)
    demo = synthetic_demonstration(np.random.default_rng(0), cfg, pick_view=4, place_view=0, rotation_bin=3)
    ds = DemoDataset(
        InMemoryEpisodes([demo]), n_negatives=2, n_hard_negatives=0, n_place_negatives=5, n_place_hard_negatives=3
    )
    ds.set_hard_views(0, pick=[8, 6], place=[8, 6, 5, 2])
    rng = np.random.default_rng(1)
    for _ in range(20):
        pick_views, place_views = ds.example(0, rng).source_views
        assert len(pick_views) == 3 and len(place_views) == 6
        assert set(place_views[1:4]) <= {8, 6, 5, 2} and len(set(place_views)) == 6
    # pick hard negatives off: its two negatives are not always the two hard views
    picks = {ds.example(0, rng).source_views[0][1:] for _ in range(30)}
    assert any(not set(p) <= {6, 8} for p in picks)


def test_offset_picks_ask_the_transport_for_the_same_spot_of_the_goal():
    # A query on another spot of the drawn part must be answered by the matching spot of the
    # (turned) goal outline: the part's yellow tip by the goal's white tip. The body alone is
    # symmetric; the tips are not, so a turn of the wrong sign sends these queries off the tip.
    cfg = SyntheticConfig(grid_k=1, height=64, width=64, half_length_px=10.0, half_width_px=2.5, margin_px=16)
    demo = synthetic_demonstration(np.random.default_rng(3), cfg, rotation_bin=2)  # a quarter turn
    ds = DemoDataset(InMemoryEpisodes([demo]), n_negatives=0, pick_offset_px=12.0, n_rotations=cfg.n_rotations)
    rng = np.random.default_rng(4)
    r, g, b = (demo.rgb[0, ..., i] for i in range(3))
    part_tip = (r > 0.9) & (g > 0.9) & (b < 0.2)
    goal_tip = demo.rgb[0].min(-1) > 0.95
    on_tip, hits, moved, n = 0, 0, 0, 800
    for _ in range(n):
        ex = ds.example(0, rng)
        assert ex.pick_label == PixelLabel(0, demo.pick.u, demo.pick.v)  # the pick net's label never moves
        (tu, tv), q = ex.pick_uv, ex.place_label
        moved += (tu, tv) != (demo.pick.u, demo.pick.v)
        if part_tip[tv, tu]:
            on_tip += 1
            hits += bool(goal_tip[q.v, q.u])
    assert 0.4 * n < moved < 0.6 * n  # about half the examples
    assert on_tip >= 10 and hits / on_tip > 0.8, (on_tip, hits)
