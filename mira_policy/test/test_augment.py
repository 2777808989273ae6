"""Rotation augmentation: images and labels turn together, and the place's rotation bin is kept
(or, with the place turn, follows the place views)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from mira_common.views import view_grid
from mira_policy.augment import draw_rotation, rotate_images, rotate_pixel
from mira_policy.dataset import DemoDataset, Demonstration, InMemoryEpisodes, PixelLabel
from mira_policy.synthetic import SyntheticConfig, synthetic_demonstration


def test_a_marked_pixel_lands_where_rotate_pixel_says():
    h, w = 40, 80
    for angle in (0.3, -1.2, math.pi / 2, 2.9):
        x = torch.zeros(1, 1, h, w)
        x[0, 0, 25, 50] = 1.0
        out = rotate_images(x, angle)[0, 0]
        v, u = divmod(int(out.argmax()), w)
        eu, ev = rotate_pixel(50, 25, angle, w, h)
        assert abs(u - eu) <= 1 and abs(v - ev) <= 1, (angle, (u, v), (eu, ev))


def test_the_reflection_fill_shows_image_content_in_the_corners():
    # A 45 deg turn brings in from outside ~a sixth of the image, the corners among them.
    h = w = 33
    x = 1.0 + torch.rand(1, 5, h, w)  # every input pixel reads 1..2
    zeros = rotate_images(x, math.pi / 4)
    mirrored = rotate_images(x, math.pi / 4, fill="reflection")
    assert float(zeros[0, :, 0, 0].abs().max()) == 0.0  # the flat fill a network never meets in a real view
    assert float((zeros == 0).float().mean()) > 0.1
    assert float(mirrored.min()) >= 1.0 and float(mirrored.max()) <= 2.0  # every pixel is image content
    inside = rotate_pixel(16, 10, math.pi / 4, w, h)  # the centre region reads the same either way
    assert torch.allclose(
        zeros[..., round(inside[1]), round(inside[0])], mirrored[..., round(inside[1]), round(inside[0])]
    )
    with pytest.raises(ValueError, match="rotation fill"):
        rotate_images(x, 0.1, fill="border-ish")


def test_the_dataset_turns_with_the_fill_it_was_given():
    views = view_grid(3, width=32, height=32)
    rgb = np.full((len(views), 32, 32, 3), 0.9, np.float32)  # light table: reads +0.4, not the zero fill
    depth = np.full((len(views), 32, 32), 0.5, np.float32)
    demo = Demonstration(rgb, depth, views, PixelLabel(2, 16, 16), PixelLabel(5, 16, 16, rotation_bin=0))
    for fill, expect_flat_corners in (("zeros", True), ("reflection", False)):
        data = DemoDataset(InMemoryEpisodes([demo]), n_negatives=2, rotation_augmentation=True,
                           place_rotation_augmentation=True, rotation_fill=fill)  # fmt: skip
        rng = np.random.default_rng(1)
        flat = 0
        for _ in range(10):
            ex = data.example(0, rng)
            for images in (ex.pick_inputs, ex.place_inputs):
                flat += int(torch.any(images[:, 0, [0, 0, -1, -1], [0, -1, 0, -1]].abs() < 0.2))
        assert (flat > 5) == expect_flat_corners, (fill, flat)


def test_a_quarter_turn_maps_image_axes_as_expected():
    # +90 deg: a pixel right of the centre moves below it (image v grows downwards)
    u, v = rotate_pixel(11.0, 5.0, math.pi / 2, 21, 11)
    assert (round(u, 6), round(v, 6)) == (10.0, 6.0)


def test_drawn_angles_keep_labels_inside():
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = draw_rotation(rng, [(10, 10), (70, 30)], 80, 40)
        for u, v in ((10, 10), (70, 30)):
            pu, pv = rotate_pixel(u, v, a, 80, 40)
            assert 4 <= pu < 76 and 4 <= pv < 36


def test_augmented_examples_move_labels_with_the_images():
    views = view_grid(3, width=32, height=16)
    rgb = np.full((len(views), 16, 32, 3), 0.5, np.float32)  # reads 0, like the padding
    depth = np.full((len(views), 16, 32), 0.5, np.float32)
    rgb[2, 8, 20] = 1.0  # the pick pixel is the only white one in its view
    rgb[5, 6, 12] = 1.0
    demo = Demonstration(rgb, depth, views, PixelLabel(2, 20, 8), PixelLabel(5, 12, 6, rotation_bin=7))
    data = DemoDataset(InMemoryEpisodes([demo]), n_negatives=2, rotation_augmentation=True)
    rng = np.random.default_rng(3)
    turned = 0
    for _ in range(10):
        ex = data.example(0, rng)
        assert ex.place_label.rotation_bin == 7
        pick_rgb = ex.pick_inputs[0, 0]  # red channel, centred on zero
        v, u = divmod(int(pick_rgb.argmax()), 32)
        assert abs(u - ex.pick_label.u) <= 1 and abs(v - ex.pick_label.v) <= 1
        assert torch.equal(ex.pick_view_input[0], ex.pick_inputs[0])
        turned += (ex.pick_label.u, ex.pick_label.v) != (20, 8)
    assert turned > 5


def _tip_angle_rad(rgb: torch.Tensor, label_uv: tuple[int, int], tip_mask: torch.Tensor) -> float:
    """Direction from the label pixel to the centroid of ``tip_mask`` pixels within 8 px of it."""
    vv, uu = torch.meshgrid(torch.arange(rgb.shape[1]), torch.arange(rgb.shape[2]), indexing="ij")
    near = tip_mask & ((uu - label_uv[0]) ** 2 + (vv - label_uv[1]) ** 2 <= 64)
    assert near.sum() >= 3
    return math.atan2(float(vv[near].float().mean()) - label_uv[1], float(uu[near].float().mean()) - label_uv[0])


def test_a_place_turn_moves_the_rotation_bin_with_the_goal():
    """The arrow part's tip (yellow) and the goal outline's (white) are measured in the example's
    own images: the goal is turned from the part by the example's bin, whatever bin it became."""
    cfg = SyntheticConfig()
    demo = synthetic_demonstration(np.random.default_rng(5), cfg, pick_view=0, place_view=3, rotation_bin=1)
    data = DemoDataset(
        InMemoryEpisodes([demo]), n_negatives=1, rotation_augmentation=True, n_rotations=cfg.n_rotations,
        place_rotation_augmentation=True,
    )  # fmt: skip
    rng = np.random.default_rng(0)
    bins = set()
    for _ in range(12):
        ex = data.example(0, rng)
        pick_rgb, place_rgb = ex.pick_inputs[0, :3], ex.place_inputs[0, :3]  # centred on zero
        yellow = (pick_rgb[0] > 0.2) & (pick_rgb[1] > 0.2) & (pick_rgb[2] < -0.2)
        white = (place_rgb > 0.2).all(0)
        part = _tip_angle_rad(pick_rgb, (ex.pick_label.u, ex.pick_label.v), yellow)
        goal = _tip_angle_rad(place_rgb, (ex.place_label.u, ex.place_label.v), white)
        turn = (goal - part - 2 * math.pi * ex.place_label.rotation_bin / cfg.n_rotations + math.pi) % (2 * math.pi)
        assert abs(turn - math.pi) < math.radians(15), (ex.place_label.rotation_bin, math.degrees(turn - math.pi))
        bins.add(ex.place_label.rotation_bin)
    assert len(bins) >= 4  # the label's bin did move
