"""Training examples from demonstrations rendered into views (the paper's tuple D plus negatives).

A ``Demonstration`` holds the V views rendered of one scene and the demonstrated pick and place
labels (view index, pixel, and for place the rotation bin). Where demonstrations come from sits
behind ``EpisodeSource`` (``__len__`` and ``__getitem__``); ``InMemoryEpisodes`` is the one here.
An example batches the positive view with ``n_negatives`` other views of the same scene: all
their pixels are the negatives of equation 5.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch

from mira_common.views import View
from mira_policy.augment import (
    check_rotation_fill,
    draw_pick_offset,
    draw_place_turn,
    draw_rotation,
    offset_place_pixel,
    rotate_images,
    rotate_pixel,
)
from mira_policy.inputs import InputConfig, view_inputs
from mira_policy.models.transport import rotation_angle_rad


@dataclass(frozen=True)
class PixelLabel:
    view_index: int
    u: int  # column
    v: int  # row
    rotation_bin: int = 0  # place only: the part turns by 2 pi bin / R about the view's +z


@dataclass
class Demonstration:
    rgb: np.ndarray  # (V, H, W, 3) in [0, 1]
    depth_m: np.ndarray  # (V, H, W), along each view's rays from its plane
    views: Sequence[View]
    pick: PixelLabel
    place: PixelLabel

    def __post_init__(self) -> None:
        n, h, w = self.depth_m.shape
        if self.rgb.shape != (n, h, w, 3) or len(self.views) != n:
            raise ValueError("rgb, depth and views disagree")
        for label in (self.pick, self.place):
            if not (0 <= label.view_index < n and 0 <= label.u < w and 0 <= label.v < h):
                raise ValueError(f"label {label} outside {n} views of {h} x {w}")


class EpisodeSource(Protocol):
    def __len__(self) -> int: ...

    def __getitem__(self, index: int) -> Demonstration: ...


class InMemoryEpisodes:
    def __init__(self, demonstrations: Sequence[Demonstration]):
        self._demos = list(demonstrations)

    def __len__(self) -> int:
        return len(self._demos)

    def __getitem__(self, index: int) -> Demonstration:
        return self._demos[index]


@dataclass
class TrainingExample:
    pick_inputs: torch.Tensor  # (1 + n_neg, C, H, W): positive pick view first
    pick_label: PixelLabel  # view_index indexes pick_inputs
    pick_view_input: torch.Tensor  # (1, C, H, W): the demonstrated pick view, for the Transport query
    pick_uv: tuple[int, int]  # the Transport's query pixel (the label's, or offset from it)
    place_inputs: torch.Tensor  # (1 + n_neg, C, H, W)
    place_label: PixelLabel  # view_index indexes place_inputs
    source_views: tuple[tuple[int, ...], tuple[int, ...]]  # view indices of the demo used, pick and place


class DemoDataset:
    """Samples ``TrainingExample``s; inputs of each demonstration are computed once and cached."""

    def __init__(
        self,
        source: EpisodeSource,
        n_negatives: int = 3,
        input_config: InputConfig | None = None,
        rotation_augmentation: bool = False,
        n_hard_negatives: int = 0,
        near_positive_rad: float = 0.0,
        pick_offset_px: float = 0.0,
        n_rotations: int = 36,
        n_place_negatives: int | None = None,
        n_place_hard_negatives: int | None = None,
        place_rotation_augmentation: bool = False,
        rotation_fill: str = "zeros",
    ):
        self.source = source
        self.rotation_augmentation = rotation_augmentation
        # The place views also turn on their own by a whole number of rotation bins, the label's
        # bin with them (augment.py): every demonstration teaches every relative rotation.
        self.place_rotation_augmentation = place_rotation_augmentation
        # what turned-in pixels read (augment.rotate_images); checked here, before any step
        self.rotation_fill = check_rotation_fill(rotation_fill)
        self.n_negatives = n_negatives
        # The place may see more negative views than the pick (None: as many): its view choice is
        # learnt from them alone, and the Transport's key network is the cheaper one to run on them.
        self.n_place_negatives = n_negatives if n_place_negatives is None else n_place_negatives
        # Of the negatives, up to this many come from the views set by ``set_hard_views`` (those the
        # current model scores highest); the rest are drawn uniformly.
        self.n_hard_negatives = n_hard_negatives
        self.n_place_hard_negatives = n_hard_negatives if n_place_hard_negatives is None else n_place_hard_negatives
        # Views looking within this angle of the positive's direction are never negatives: one
        # grid step away they show the same surfaces nearly the same way, and a pick from them
        # is within the task's tolerance.
        self.near_positive_rad = near_positive_rad
        # Half of the examples ask the Transport with a pick up to this far from the demonstrated
        # one (see augment.py); the pick network's own label never moves.
        self.pick_offset_px = pick_offset_px
        self.n_rotations = n_rotations
        self.input_config = input_config if input_config is not None else InputConfig()
        self._inputs: dict[int, torch.Tensor] = {}
        # labels and views of each demonstration, kept so a step does not reload its images
        self._meta: dict[int, tuple[Sequence[View], PixelLabel, PixelLabel]] = {}
        self.hard_views: dict[int, tuple[tuple[int, ...], tuple[int, ...]]] = {}  # index -> (pick, place)

    def __len__(self) -> int:
        return len(self.source)

    def inputs(self, index: int) -> torch.Tensor:
        if index not in self._inputs:
            demo = self.source[index]
            self._inputs[index] = view_inputs(demo.rgb, demo.depth_m, demo.views, self.input_config)
            self._meta[index] = (list(demo.views), demo.pick, demo.place)
        return self._inputs[index]

    def views(self, index: int) -> Sequence[View]:
        self.inputs(index)
        return self._meta[index][0]

    def label(self, index: int, kind: str) -> PixelLabel:
        """The demonstration's own ``kind`` ("pick"/"place") label (view index into its views)."""
        self.inputs(index)
        return self._meta[index][1 if kind == "pick" else 2]

    def negative_candidates(self, index: int, kind: str) -> list[int]:
        """Views of demonstration ``index`` that may be negatives for its ``kind`` ("pick"/"place") label."""
        positive = self.label(index, kind).view_index
        views = self.views(index)
        axis = views[positive].direction
        cos_near = np.cos(self.near_positive_rad)
        return [
            i
            for i, view in enumerate(views)
            if i != positive and (self.near_positive_rad <= 0.0 or float(view.direction @ axis) < cos_near)
        ]

    def set_hard_views(self, index: int, pick: Sequence[int], place: Sequence[int]) -> None:
        self.hard_views[index] = (tuple(int(i) for i in pick), tuple(int(i) for i in place))

    def _views_with(self, index: int, kind: str, rng: np.random.Generator) -> tuple[int, ...]:
        positive = self.label(index, kind).view_index
        candidates = self.negative_candidates(index, kind)
        hard_pool = [i for i in self.hard_views.get(index, ((), ()))[kind == "place"] if i in candidates]
        n_negatives = self.n_place_negatives if kind == "place" else self.n_negatives
        n_hard = self.n_place_hard_negatives if kind == "place" else self.n_hard_negatives
        n_hard = min(n_hard, n_negatives, len(hard_pool))
        hard = [int(i) for i in rng.choice(hard_pool, size=n_hard, replace=False)] if n_hard else []
        rest = np.array([i for i in candidates if i not in hard], dtype=int)
        k = min(n_negatives - n_hard, len(rest))
        return (positive, *hard, *(int(i) for i in rng.choice(rest, size=k, replace=False)))

    def example(self, index: int, rng: np.random.Generator) -> TrainingExample:
        x = self.inputs(index)
        pick, place = self.label(index, "pick"), self.label(index, "place")
        pick_views = self._views_with(index, "pick", rng)
        place_views = self._views_with(index, "place", rng)
        pick_in, place_in = x[list(pick_views)], x[list(place_views)]
        (pu, pv), (qu, qv) = (pick.u, pick.v), (place.u, place.v)
        (tu, tv) = (pu, pv)  # the pick the Transport is asked with
        rotation_bin = place.rotation_bin
        h, w = x.shape[-2:]
        if self.pick_offset_px > 0.0 and rng.uniform() < 0.5:
            du, dv = (round(c) for c in draw_pick_offset(rng, self.pick_offset_px))
            angle = rotation_angle_rad(rotation_bin, self.n_rotations)
            su, sv = (round(c) for c in offset_place_pixel((qu, qv), (du, dv), angle))
            if 0 <= tu + du < w and 0 <= tv + dv < h and 0 <= su < w and 0 <= sv < h:
                (tu, tv), (qu, qv) = (tu + du, tv + dv), (su, sv)
        if self.rotation_augmentation:
            angle = draw_rotation(rng, [(pu, pv), (tu, tv), (qu, qv)], w, h)
            if angle != 0.0:
                fill = self.rotation_fill
                pick_in, place_in = rotate_images(pick_in, angle, fill), rotate_images(place_in, angle, fill)
                (pu, pv), (tu, tv), (qu, qv) = (
                    tuple(round(c) for c in rotate_pixel(u, v, angle, w, h)) for u, v in ((pu, pv), (tu, tv), (qu, qv))
                )
        if self.place_rotation_augmentation:
            k = draw_place_turn(rng, (qu, qv), w, h, self.n_rotations)
            if k:
                angle = rotation_angle_rad(k, self.n_rotations)
                place_in = rotate_images(place_in, angle, self.rotation_fill)
                qu, qv = (round(c) for c in rotate_pixel(qu, qv, angle, w, h))
                rotation_bin = (rotation_bin + k) % self.n_rotations
        return TrainingExample(
            pick_inputs=pick_in,
            pick_label=PixelLabel(0, pu, pv),
            pick_view_input=pick_in[:1],  # the positive pick view comes first (_views_with)
            pick_uv=(tu, tv),
            place_inputs=place_in,
            place_label=PixelLabel(0, qu, qv, rotation_bin),
            source_views=(pick_views, place_views),
        )
