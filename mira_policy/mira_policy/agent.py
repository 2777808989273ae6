"""The MIRA agent: pick over all pixels of all views, then pick-conditioned Transport placing.

Actions come back as base_link poses of the tool: the position is the view's ray through the chosen
pixel at the rendered depth, the orientation is the view's rotation (tool z = ray direction), turned
about the view axis by the place rotation. Pick uses no in-plane turn (the cup is round).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from mira_common.frames import make_transform, rotation_z
from mira_common.views import View
from mira_policy.inputs import InputConfig, view_inputs
from mira_policy.models.fcn import parameter_count
from mira_policy.models.pick import PickConfig, PickNet
from mira_policy.models.transport import PlaceChoice, TransportConfig, TransportNet, fft_correlate


@dataclass(frozen=True)
class AgentConfig:
    pick: PickConfig = field(default_factory=PickConfig)
    transport: TransportConfig = field(default_factory=TransportConfig)
    inputs: InputConfig = field(default_factory=InputConfig)
    fine_pairs: int = 24  # (view, rotation) pairs searched at full resolution after the coarse pass
    # With the Transport's own coarse networks (trained on negative views, unlike the full-resolution
    # term) the full-resolution pass searches every rotation of this many best coarse views instead.
    fine_views: int = 1
    view_batch: int = 11
    channels_last: bool = True  # about 3x faster convolutions on CPU
    # Pick networks whose action values are averaged (1: the paper's one network). More than one
    # come only from ``mira_policy.assemble``: networks trained apart err on different layouts.
    pick_ensemble: int = 1

    def __post_init__(self) -> None:
        if self.pick_ensemble < 1:
            raise ValueError(f"pick_ensemble must be at least 1, not {self.pick_ensemble}")
        for name, fcn, wanted in (
            ("pick", self.pick.fcn, self.inputs.pick_channels),
            ("transport", self.transport.fcn, self.inputs.transport_channels),
        ):
            reads = tuple(range(self.inputs.channels)) if fcn.input_channels is None else tuple(fcn.input_channels)
            if reads != wanted:
                raise ValueError(f"the {name} network reads input channels {reads}, the inputs give it {wanted}")


@dataclass(frozen=True)
class PickChoice:
    view_index: int
    u: int
    v: int
    value: float


@dataclass
class PickPlaceAction:
    T_base_pick: np.ndarray  # 4x4 tool pose (z = approach)
    T_base_place: np.ndarray
    pick: PickChoice
    place: PlaceChoice
    timings_s: dict[str, float]


def pixel_to_pose(view: View, u: float, v: float, depth_m: float, angle_rad: float = 0.0) -> np.ndarray:
    """Tool pose at the surface point seen at (u, v), approaching along the view ray, turned about it."""
    R = view.T_base_view[:3, :3] @ rotation_z(angle_rad)
    return make_transform(R, view.pixel_to_point(u, v, depth_m))


def pose_to_pixel(view: View, T_base_tool: np.ndarray) -> tuple[float, float, float, float]:
    """(u, v, depth_m, angle_rad) of a tool pose in a view; the tool z should match the view ray."""
    u, v, depth = view.point_to_pixel(T_base_tool[:3, 3])
    R_view_tool = view.T_base_view[:3, :3].T @ T_base_tool[:3, :3]
    return u, v, depth, math.atan2(R_view_tool[1, 0], R_view_tool[0, 0])


def rotation_bin(angle_rad: float, n_rotations: int) -> int:
    return round(angle_rad / (2.0 * math.pi / n_rotations)) % n_rotations


class MiraAgent(nn.Module):
    def __init__(self, config: AgentConfig = AgentConfig()):
        super().__init__()
        self.config = config
        self.pick_net = PickNet(config.pick)
        # Empty for one network, so that a single network's checkpoint has the same keys as ever.
        self.extra_pick_nets = nn.ModuleList(PickNet(config.pick) for _ in range(config.pick_ensemble - 1))
        self.transport = TransportNet(config.transport)

    @property
    def pick_nets(self) -> list[PickNet]:
        return [self.pick_net, *self.extra_pick_nets]

    def parameter_counts(self) -> dict[str, int]:
        counts = {
            "pick": sum(parameter_count(net) for net in self.pick_nets),
            "transport_query": parameter_count(self.transport.query),
            "transport_key": parameter_count(self.transport.key),
        }
        if self.transport.coarse_query is not None:
            counts["transport_coarse_query"] = parameter_count(self.transport.coarse_query)
            counts["transport_coarse_key"] = parameter_count(self.transport.coarse_key)
        return counts

    def run_batched(self, net: nn.Module, x: torch.Tensor) -> torch.Tensor:
        """``net`` (one of this agent's networks) over (V, C, H, W) views, ``view_batch`` views at a
        time on the agent's device and memory format: the passes inference and hard mining share."""
        device = next(self.parameters()).device
        outs = []
        for i in range(0, x.shape[0], self.config.view_batch):
            xb = x[i : i + self.config.view_batch].to(device)
            if self.config.channels_last:
                xb = xb.contiguous(memory_format=torch.channels_last)
            outs.append(net(xb).contiguous())
        return torch.cat(outs)

    @torch.inference_mode()
    def act(self, rgb: np.ndarray, depth_m: np.ndarray, views: Sequence[View]) -> PickPlaceAction:
        """(V, H, W, 3) RGB in [0, 1], (V, H, W) depth in metres, the V views they were rendered from."""
        return self.act_on_inputs(view_inputs(rgb, depth_m, views, self.config.inputs), depth_m, views)

    @torch.inference_mode()
    def act_on_inputs(self, x: torch.Tensor, depth_m: np.ndarray, views: Sequence[View]) -> PickPlaceAction:
        was_training = self.training
        self.eval()
        if self.config.channels_last:
            with torch.inference_mode(False):  # parameters must stay trainable after acting
                self.to(memory_format=torch.channels_last)
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        pick = self.choose_pick(x)
        t1 = time.perf_counter()
        timings["pick_fcn_argmax"] = t1 - t0
        place, place_timings = self.choose_place(x, pick)
        timings.update(place_timings)
        self.train(was_training)
        T_pick = pixel_to_pose(views[pick.view_index], pick.u, pick.v, float(depth_m[pick.view_index, pick.v, pick.u]))
        T_place = pixel_to_pose(
            views[place.view_index],
            place.u,
            place.v,
            float(depth_m[place.view_index, place.v, place.u]),
            place.angle_rad,
        )
        return PickPlaceAction(T_pick, T_place, pick, place, timings)

    @torch.inference_mode()
    def pick_logits(self, x: torch.Tensor) -> torch.Tensor:
        """(V, C, H, W) view inputs -> (V, H, W) pick action values: of an ensemble, the mean of its
        networks' values (a product of their softmax distributions over all pixels of all views)."""
        if not self.extra_pick_nets:
            return self.run_batched(self.pick_net, x)
        return torch.stack([self.run_batched(net, x) for net in self.pick_nets]).mean(0)

    @torch.inference_mode()
    def place_logits_in_view(self, x: torch.Tensor, pick_view_index: int, pick_uv: tuple[int, int], view_index: int):
        """(R, H, W) full-resolution place values of one place view, for a pick at ``pick_uv`` of ``pick_view_index``."""
        query = self.run_batched(self.transport.query, x[pick_view_index : pick_view_index + 1])
        keys = self.run_batched(self.transport.key, x[view_index : view_index + 1])
        return fft_correlate(keys, self.transport.kernels(query, pick_uv))[0]

    @torch.inference_mode()
    def coarse_place_view_scores(
        self, pick_view: torch.Tensor, pick_uv: tuple[int, int], place_views: torch.Tensor
    ) -> torch.Tensor:
        """(V,) best coarse Transport value (any rotation) of each of the (V, C, H, W) ``place_views``
        for a pick at ``pick_uv`` of the (1, C, H, W) ``pick_view``: what ranks views for the place."""
        tr = self.transport
        kernels = tr.kernels(self.run_batched(tr.coarse_query_net, pick_view), pick_uv, coarse=True)
        keys = self.run_batched(tr.coarse_key_net, place_views)
        return tr.coarse_scores(kernels, keys, self.config.view_batch).amax(1)

    @torch.inference_mode()
    def choose_pick(self, x: torch.Tensor) -> PickChoice:
        """Argmax of the pick values over all pixels of all (V, C, H, W) views."""
        logits = self.pick_logits(x)
        h, w = logits.shape[-2:]
        flat = int(logits.flatten().argmax())
        view, rest = divmod(flat, h * w)
        return PickChoice(view, rest % w, rest // w, float(logits.flatten()[flat]))

    @torch.inference_mode()
    def choose_place(
        self,
        x: torch.Tensor,
        pick: PickChoice,
        place_views: Sequence[int] | None = None,
        full_resolution: Callable[[list[int]], None] | None = None,
    ) -> tuple[PlaceChoice, dict[str, float]]:
        """The place for ``pick`` searched over every view of ``x`` (or only ``place_views``; the
        choice's view_index is then into ``place_views``).

        ``full_resolution(indices)``, when given, makes those views of ``x`` full-resolution renders
        in place (``mira_policy.inference.PreparedViews.fill``): the others may be upsampled coarse
        renders, which only the coarse pass reads."""
        t0 = time.perf_counter()
        tr = self.transport
        pick_view = x[pick.view_index : pick.view_index + 1]
        query = self.run_batched(tr.query, pick_view)
        kernels_fine = tr.kernels(query, (pick.u, pick.v))
        coarse_query = query if tr.coarse_query is None else self.run_batched(tr.coarse_query, pick_view)
        kernels_coarse = tr.kernels(coarse_query, (pick.u, pick.v), coarse=True)
        t1 = time.perf_counter()
        cfg = self.config
        indices = list(range(x.shape[0])) if place_views is None else list(place_views)
        if full_resolution is not None and (tr.coarse_key is None or cfg.fine_views <= 0):
            full_resolution(indices)  # the full-resolution keys of every view are searched
        candidates = x if place_views is None else x[indices]
        if tr.coarse_key is None or cfg.fine_views <= 0:
            keys = self.run_batched(tr.key, candidates)
            coarse_keys = None if tr.coarse_key is None else self.run_batched(tr.coarse_key, candidates)
            timings = {"place_query_kernels": t1 - t0, "place_key_fcn": time.perf_counter() - t1}
            place = tr.search(kernels_fine, kernels_coarse, keys, cfg.fine_pairs, cfg.view_batch, timings, coarse_keys)
            return place, timings
        # The coarse networks choose the views: the full-resolution key network runs on those alone.
        coarse_keys = self.run_batched(tr.coarse_key, candidates)
        t2 = time.perf_counter()
        chosen = tr.best_coarse_views(kernels_coarse, coarse_keys, cfg.fine_views, cfg.view_batch)
        t3 = time.perf_counter()
        if full_resolution is not None:
            full_resolution([indices[i] for i in chosen])
            candidates = x if place_views is None else x[indices]
        keys = self.run_batched(tr.key, candidates[chosen])
        t4 = time.perf_counter()
        timings = {"place_query_kernels": t1 - t0, "place_key_fcn": (t2 - t1) + (t4 - t3)}
        every_pair = len(chosen) * tr.config.n_rotations  # exhaustive over the chosen views
        place = tr.search(kernels_fine, kernels_coarse, keys, every_pair, cfg.view_batch)
        timings.update({"place_search_coarse": t3 - t2, "place_search_fine": time.perf_counter() - t4})
        return dataclasses.replace(place, view_index=chosen[place.view_index]), timings
