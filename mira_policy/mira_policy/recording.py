"""What a demonstration stores, from its two tip poses and the fitted scene: the views to render and
the episode made of their renders. One recipe for every demonstration, whether the poses came from
the sim's oracle (``collect_demos``) or from a person (the teach node): a policy cannot tell them apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mira_common.capture_set import CaptureSet
from mira_common.views import View, view_grid
from mira_policy.episodes import StoredEpisode, ViewLabel, surface_offset_m
from mira_policy.labels import DemonstrationLabels, demonstration_labels

DEMO_NEGATIVE_VIEWS = 120  # of the 121-view grid: every other view may be a negative


class LabelsOutsideViews(ValueError):
    """The tip poses fall outside the views aligned with them: no demonstration can be made."""


@dataclass(frozen=True)
class DemonstrationViews:
    labels: DemonstrationLabels
    views: list[View]  # the pick's aligned view, the place's, then the negatives
    roles: list[str]


def demonstration_views(
    T_base_tip_pick: np.ndarray,
    T_base_tip_place: np.ndarray,
    rng: np.random.Generator,
    n_negatives: int,
    grid_k: int = 11,
    projection: str = "orthographic",
) -> DemonstrationViews:
    """The views one demonstration renders: aligned with each tip pose (``mira_policy.labels``)
    and ``n_negatives`` distinct views of the test-time grid drawn with ``rng``."""
    labels = demonstration_labels(T_base_tip_pick, T_base_tip_place, projection=projection)
    if not labels.in_view():
        raise LabelsOutsideViews(f"label pixels outside the aligned views: pick {labels.pick}, place {labels.place}")
    grid = view_grid(k=grid_k, projection=projection)
    negatives = [grid[int(i)] for i in rng.choice(len(grid), size=min(n_negatives, len(grid)), replace=False)]
    views = [labels.pick_view, labels.place_view, *negatives]
    return DemonstrationViews(labels, views, ["pick", "place"] + ["negative"] * len(negatives))


def demonstration_episode(
    task: str,
    planned: DemonstrationViews,
    rgb: np.ndarray,
    depth_m: np.ndarray,
    info: dict,
    capture: CaptureSet | None,
    *,
    seed: int | None = None,
    distribution: str | None = None,
    oracle: dict | None = None,
    taught: dict | None = None,
) -> StoredEpisode:
    """The episode of ``planned``'s views rendered as ``rgb``, ``depth_m``; ``info`` gains the
    rendered depth error at the labels (``label_depth_error_mm``)."""
    labels = planned.labels
    pick = ViewLabel(0, labels.pick.u, labels.pick.v, labels.pick.depth_m, 0.0)
    place = ViewLabel(1, labels.place.u, labels.place.v, labels.place.depth_m, labels.place.angle_rad)
    info = {
        **info,
        "label_depth_error_mm": {
            "pick": 1e3 * surface_offset_m(depth_m, pick, "pick"),
            "place": 1e3 * surface_offset_m(depth_m, place, "place"),
        },
    }
    return StoredEpisode(
        task=task,
        distribution=distribution,
        seed=seed,
        views=planned.views,
        roles=planned.roles,
        rgb=rgb,
        depth_m=depth_m,
        pick=pick,
        place=place,
        oracle=oracle,
        taught=taught,
        labels_extra={
            "theta_pick_rad": labels.theta_pick_rad,
            "T_base_tip_pick": labels.T_base_tip_pick.tolist(),
            "T_base_tip_place": labels.T_base_tip_place.tolist(),
        },
        info=info,
        capture=capture,
    )
