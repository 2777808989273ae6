import math

import pytest
import torch

from mira_policy.models.losses import flat_label_index, pick_loss, place_loss, unravel_label_index


def test_constant_logits_give_log_of_candidate_count():
    logits = torch.zeros(5, 8, 12)
    assert pick_loss(logits, 2, u=3, v=4).item() == pytest.approx(math.log(5 * 8 * 12), rel=1e-6)
    assert pick_loss(logits, 2, u=3, v=4, multiview_negatives=False).item() == pytest.approx(math.log(8 * 12), rel=1e-6)
    place = torch.zeros(3, 6, 8, 12)
    assert place_loss(place, 1, 3, 4, 5).item() == pytest.approx(math.log(3 * 6 * 8 * 12), rel=1e-6)
    assert place_loss(place, 1, 3, 4, 5, multiview_negatives=False).item() == pytest.approx(
        math.log(6 * 8 * 12), rel=1e-6
    )


def test_gradient_pushes_up_only_the_demonstrated_candidate():
    logits = torch.randn(4, 6, 7, 9, requires_grad=True)
    place_loss(logits, 2, u=5, v=3, rotation_bin=4).backward()
    grad = logits.grad
    # d(-log softmax)/d logits = softmax - onehot: negative only at the label
    assert (grad < 0).sum() == 1
    assert grad[2, 4, 3, 5] < 0
    assert grad.sum().abs() < 1e-5
    raised = logits.detach().clone()
    raised[2, 4, 3, 5] += 1.0
    assert place_loss(raised, 2, 5, 3, 4) < place_loss(logits.detach(), 2, 5, 3, 4)
    lowered_elsewhere = logits.detach().clone()
    lowered_elsewhere[0, 4, 3, 5] -= 3.0  # a negative view's candidate
    assert place_loss(lowered_elsewhere, 2, 5, 3, 4) < place_loss(logits.detach(), 2, 5, 3, 4)
    # the ablation ignores other views entirely
    assert place_loss(lowered_elsewhere, 2, 5, 3, 4, False) == place_loss(logits.detach(), 2, 5, 3, 4, False)


def test_label_index_maps_back_to_view_pixel_and_rotation():
    shape = (6, 7, 9)  # (R, H, W)
    for view, pos in [(0, (0, 0, 0)), (3, (5, 6, 8)), (2, (1, 4, 2))]:
        index = flat_label_index(view, pos, shape)
        assert unravel_label_index(index, shape) == (view, pos)
        logits = torch.full((4, *shape), -1.0)
        logits[view][pos] = 1.0
        assert int(logits.flatten().argmax()) == index
    # pick: position is (v, u)
    logits = torch.zeros(3, 7, 9)
    logits[1, 6, 2] = 15.0
    assert pick_loss(logits, 1, u=2, v=6) < 1e-3
    assert pick_loss(logits, 1, u=6, v=2) > 5.0
    with pytest.raises(ValueError):
        flat_label_index(0, (7, 0, 0), shape)
