"""The paper's equation 5: one softmax over the positive view's candidates and those of the negative views.

Logits are per-view stacks: pick ``(V, H, W)``, place ``(V, R, H, W)``. The label is the demonstrated
candidate in the positive view; every candidate of every other view in the batch is a negative.
With ``multiview_negatives=False`` (the ablation) the softmax covers the positive view only.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def flat_label_index(view_index: int, position: tuple[int, ...], view_shape: tuple[int, ...]) -> int:
    """Index of ``(view_index, *position)`` in the flattened ``(V, *view_shape)`` logits."""
    if len(position) != len(view_shape):
        raise ValueError("position and view_shape differ in length")
    index = view_index
    for p, n in zip(position, view_shape):
        if not 0 <= p < n:
            raise ValueError(f"position {position} outside {view_shape}")
        index = index * n + p
    return index


def unravel_label_index(index: int, view_shape: tuple[int, ...]) -> tuple[int, tuple[int, ...]]:
    """Inverse of ``flat_label_index``: (view_index, position)."""
    position = []
    for n in reversed(view_shape):
        position.append(index % n)
        index //= n
    return index, tuple(reversed(position))


def multiview_nll(
    logits: torch.Tensor, view_index: int, position: tuple[int, ...], multiview_negatives: bool = True
) -> torch.Tensor:
    """-log p(label) under one softmax over the candidates (all views, or the positive view only)."""
    view_shape = tuple(logits.shape[1:])
    if multiview_negatives:
        flat = logits.reshape(1, -1)
        target = flat_label_index(view_index, position, view_shape)
    else:
        flat = logits[view_index].reshape(1, -1)
        target = flat_label_index(0, position, view_shape)
    return F.cross_entropy(flat, torch.tensor([target], device=logits.device))


def pick_loss(logits: torch.Tensor, view_index: int, u: int, v: int, multiview_negatives: bool = True) -> torch.Tensor:
    """(V, H, W) pick logits, label pixel (u, v) = (column, row) in view ``view_index``."""
    return multiview_nll(logits, view_index, (v, u), multiview_negatives)


def place_loss(
    logits: torch.Tensor, view_index: int, u: int, v: int, rotation_bin: int, multiview_negatives: bool = True
) -> torch.Tensor:
    """(V, R, H, W) place logits, label at (rotation_bin, v, u) in view ``view_index``."""
    return multiview_nll(logits, view_index, (rotation_bin, v, u), multiview_negatives)
