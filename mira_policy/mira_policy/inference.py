"""The agent behind the policy node: pick and pick-conditioned place answers with score and value map.

No ROS here; ``policy_node`` only converts messages. Conventions of the answers:
- ``T_base_tip`` is the suction tip pose: at the surface point of the chosen pixel (rendered depth),
  z along the view's rays (into the surface), turned about them by the place rotation.
  The depth used is the reference depth near the pixel (``mira_policy.surface_depth``) minus the training run's median ``surface_offsets_m`` (how far
  the rendered surface lay beyond the demonstrated tip at the label pixels: the render's depth bias
  for picks, the goal surface below the released part for places), i.e. the tip is moved back
  along the ray by that much.
- Pixels without a rendered surface (NaN depth) cannot be chosen.
- ``score`` is a probability under the loss's softmax (equation 5): for the pick over every pixel
  of every view; for the place over every pixel and rotation of the chosen place view (the
  coarse-to-fine search never computes the full-resolution values of the other views).
- ``value_map`` is the chosen view's action values (place: the best rotation per pixel).
- With ``refine_place`` the place pose lies between the samples: the rotation and the pixel where
  a parabola through the peak's neighbours peaks (``rotation_bin``, ``u`` and ``v`` stay the
  sampled peak; ``angle_rad`` and ``T_base_tip`` are refined).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch

from mira_common.views import View
from mira_policy.agent import MiraAgent, PickChoice, pixel_to_pose
from mira_policy.checkpoints import load_agent, read_run_info
from mira_policy.inputs import view_inputs
from mira_policy.surface_depth import reference_depth_m

# render(indices) -> (rgb (N, H, W, 3) uint8, depth (N, H, W) float32) of those views at full resolution
RenderFn = Callable[[list[int]], tuple[np.ndarray, np.ndarray]]


def tip_pose_at_pixel(
    view: View,
    depth_m: np.ndarray,
    u: float,
    v: float,
    kind: str,
    offset_m: float,
    angle_rad: float = 0.0,
    surface_pixel: tuple[int, int] | None = None,
) -> tuple[np.ndarray, float]:
    """The tip pose a pixel of a rendered view stands for, and the surface depth it was placed from.

    The one conversion of a (view, pixel) into a pose: the policy's answers and a person's clicks
    alike. The surface is read near the pixel (``mira_policy.surface_depth``, at ``surface_pixel``,
    by default the nearest pixel), the tip is ``offset_m`` in front of it along the view's ray (the
    model's learned surface offset), turned ``angle_rad`` about the ray. ValueError when the
    pixel is outside the view or no surface is rendered there."""
    h, w = depth_m.shape
    su, sv = surface_pixel if surface_pixel is not None else (round(float(u)), round(float(v)))
    if not (0 <= su < w and 0 <= sv < h):
        raise ValueError(f"pixel ({u:.1f}, {v:.1f}) outside the {w}x{h} view")
    surface_m = reference_depth_m(depth_m, su, sv, kind)
    if not math.isfinite(surface_m):
        raise ValueError(f"no surface rendered at pixel ({su}, {sv}) of the view")
    return pixel_to_pose(view, u, v, surface_m - offset_m, angle_rad), surface_m


@dataclass
class PreparedViews:
    """The view grid as the networks read it. Views may come from coarse renders upsampled to the
    full size (``full_resolution`` False): the search ranks views on those and ``fill`` renders at
    full resolution the ones that can still win; answers are only ever read off full-resolution views."""

    rgb: np.ndarray  # (V, H, W, 3) uint8
    depth_m: np.ndarray  # (V, H, W) float32
    views: Sequence[View]
    x: torch.Tensor  # (V, C, H, W) network inputs (mira_policy.inputs)
    full_resolution: np.ndarray | None = None  # (V,) bool; None: every view is
    render_full: RenderFn | None = None  # renders views at full resolution (needed while some are coarse)
    inputs: Callable[[np.ndarray, np.ndarray, Sequence[View]], torch.Tensor] | None = None  # rgb, depth -> x
    fill_s: float = 0.0  # time spent in ``fill`` (rendering and inputs)

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.depth_m)

    def is_full(self, index: int) -> bool:
        return self.full_resolution is None or bool(self.full_resolution[index])

    def fill(self, indices: Sequence[int]) -> None:
        """Make these views full-resolution renders (rendered now unless they are already)."""
        missing = sorted({int(i) for i in indices if not self.is_full(int(i))})
        if not missing:
            return
        if self.render_full is None or self.inputs is None:
            raise ValueError("coarse views without a way to render them at full resolution")
        t0 = time.perf_counter()
        rgb, depth = self.render_full(missing)
        if rgb.shape[1:] != self.rgb.shape[1:] or depth.shape[1:] != self.depth_m.shape[1:]:
            raise ValueError(f"full-resolution renders of {rgb.shape[1:3]}, expected {self.rgb.shape[1:3]}")
        self.rgb[missing], self.depth_m[missing] = rgb, depth.astype(np.float32)
        self.x[missing] = self.inputs(rgb, depth, [self.views[i] for i in missing]).to(self.x.dtype)
        self.full_resolution[missing] = True
        self.fill_s += time.perf_counter() - t0


def upsample_views(rgb: np.ndarray, depth_m: np.ndarray, factor: int) -> tuple[np.ndarray, np.ndarray]:
    """(V, h, w, 3) uint8 and (V, h, w) renders of views with ``factor`` times the pixel size -> the
    full-size grid: coarse pixel (u, v) is full pixel (factor u, factor v) (the views' rays line up
    there, ``mira_common.views``), RGB linear in between, depth that of the nearest coarse pixel
    at or before (a surface edge stays an edge, NaN stays NaN)."""
    _, h, w = depth_m.shape

    def axis(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pos = np.arange(n * factor) / factor
        i0 = np.minimum(np.floor(pos).astype(int), n - 1)
        return i0, np.minimum(i0 + 1, n - 1), (pos - i0).astype(np.float32)

    r0, r1, wr = axis(h)
    c0, c1, wc = axis(w)
    f = rgb.astype(np.float32)
    rows = f[:, r0] * (1 - wr)[None, :, None, None] + f[:, r1] * wr[None, :, None, None]
    full = rows[:, :, c0] * (1 - wc)[None, None, :, None] + rows[:, :, c1] * wc[None, None, :, None]
    return np.clip(np.round(full), 0, 255).astype(np.uint8), depth_m[:, r0][:, :, c0].astype(np.float32)


@dataclass
class PolicyAnswer:
    view_index: int
    u: int
    v: int
    T_base_tip: np.ndarray
    score: float  # probability, see the module doc
    value: float  # the raw action value (logit) of the choice
    value_map: np.ndarray  # (H, W) float32, NaN where no surface
    rotation_bin: int = 0
    angle_rad: float = 0.0
    timings_s: dict[str, float] = field(default_factory=dict)


def heat_map(values: np.ndarray, mark_uv: tuple[int, int] | None = None) -> np.ndarray:
    """(H, W) values (NaN: none) -> (H, W, 3) uint8 RGB, blue low to red high, black where NaN, choice circled."""
    finite = np.isfinite(values)
    out = np.zeros((*values.shape, 3), dtype=np.uint8)
    if finite.any():
        lo, hi = float(values[finite].min()), float(values[finite].max())
        scaled = np.zeros(values.shape, dtype=np.uint8)
        scaled[finite] = np.round(255.0 * (values[finite] - lo) / max(hi - lo, 1e-12)).astype(np.uint8)
        rgb = cv2.cvtColor(cv2.applyColorMap(scaled, cv2.COLORMAP_JET), cv2.COLOR_BGR2RGB)
        out[finite] = rgb[finite]
    if mark_uv is not None:
        cv2.circle(out, (int(mark_uv[0]), int(mark_uv[1])), 4, (255, 255, 255), 1)
    return out


def parabolic_peak_offset(left: float, centre: float, right: float) -> float:
    """Where the parabola through three equally spaced values peaks, in samples from the centre
    one (in [-0.5, 0.5] when the centre is the largest; 0 where the three are not a peak)."""
    curvature = left - 2.0 * centre + right
    if not (math.isfinite(curvature) and curvature < 0.0):
        return 0.0
    return float(np.clip(0.5 * (left - right) / curvature, -0.5, 0.5))


def refined_place_peak(logits: torch.Tensor, rot: int, v: int, u: int) -> tuple[float, float, float]:
    """(rotation bin, v, u) of the place peak between the samples: a parabola through each axis's
    neighbours of the (R, H, W) values at the argmax: a tight slot forgives a fraction of a 10 deg
    bin and of a 3 mm pixel (docs/design_notes.md)."""
    n_rot, h, w = logits.shape
    at = logits.float()
    centre = float(at[rot, v, u])
    d_rot = parabolic_peak_offset(float(at[(rot - 1) % n_rot, v, u]), centre, float(at[(rot + 1) % n_rot, v, u]))
    d_v = parabolic_peak_offset(float(at[rot, v - 1, u]), centre, float(at[rot, v + 1, u])) if 0 < v < h - 1 else 0.0
    d_u = parabolic_peak_offset(float(at[rot, v, u - 1]), centre, float(at[rot, v, u + 1])) if 0 < u < w - 1 else 0.0
    return rot + d_rot, v + d_v, u + d_u


def _masked_softmax_choice(logits: torch.Tensor, valid: torch.Tensor) -> tuple[int, float, float]:
    """(flat index of the best valid candidate, its probability among the valid ones, its logit)."""
    masked = torch.where(valid, logits.float(), torch.tensor(-torch.inf))
    flat = masked.flatten()
    index = int(flat.argmax())
    value = float(flat[index])
    return index, float(torch.exp(flat[index] - torch.logsumexp(flat, 0))), value


class Policy:
    def __init__(
        self,
        agent: MiraAgent,
        step: int = 0,
        source: str = "",
        surface_offsets_m: dict[str, float] | None = None,
        refine_place: bool = False,
        pick_fine_views: int = 12,
    ):
        self.agent = agent.eval()
        # With coarse views (PreparedViews): this many views, best by their coarse pick values,
        # are rendered at full resolution and searched for the pick.
        if pick_fine_views < 1:
            raise ValueError(f"pick_fine_views must be at least 1, got {pick_fine_views}")
        self.pick_fine_views = pick_fine_views
        self.refine_place = refine_place  # the place between rotation bins and pixels (refined_place_peak)
        offsets = surface_offsets_m or {}
        self.pick_offset_m = float(offsets.get("pick", 0.0))
        self.place_offset_m = float(offsets.get("place", 0.0))
        if agent.config.channels_last:
            agent.to(memory_format=torch.channels_last)
        self.step = step
        self.source = source

    @classmethod
    def from_checkpoint(
        cls, path: Path | str, device: str = "cpu", refine_place: bool = False, pick_fine_views: int = 12
    ) -> Policy:
        agent, step = load_agent(path, device)
        info = read_run_info(path) or {}
        return cls(agent, step, str(path), info.get("surface_offsets_m"), refine_place, pick_fine_views)

    @property
    def n_rotations(self) -> int:
        return self.agent.config.transport.n_rotations

    def inputs(self, rgb: np.ndarray, depth_m: np.ndarray, views: Sequence[View]) -> torch.Tensor:
        return view_inputs(rgb.astype(np.float32) / 255.0, depth_m, views, self.agent.config.inputs)

    def prepare(self, rgb: np.ndarray, depth_m: np.ndarray, views: Sequence[View]) -> PreparedViews:
        return PreparedViews(rgb, depth_m.astype(np.float32), list(views), self.inputs(rgb, depth_m, views))

    def prepare_coarse(
        self, rgb: np.ndarray, depth_m: np.ndarray, views: Sequence[View], factor: int, render_full: RenderFn
    ) -> PreparedViews:
        """Views rendered with ``factor`` times the pixel size, upsampled; ``render_full`` renders
        the ones the search needs at full resolution."""
        rgb_full, depth_full = upsample_views(rgb, depth_m, factor)
        n = len(views)
        return PreparedViews(
            rgb_full,
            depth_full,
            list(views),
            self.inputs(rgb_full, depth_full, views),
            full_resolution=np.zeros(n, dtype=bool),
            render_full=render_full,
            inputs=self.inputs,
        )

    @torch.inference_mode()
    def pick(self, prepared: PreparedViews) -> PolicyAnswer:
        """The best pick over every pixel of every view. With coarse views, the ``pick_fine_views``
        best of them (by their best valid value) are rendered at full resolution and valued again,
        and the pick is the best of those; its score is over the values of all views as they stand."""
        t0 = time.perf_counter()
        logits = self.agent.pick_logits(prepared.x).cpu()
        valid = torch.from_numpy(prepared.valid)
        if not bool(valid.any()):
            raise ValueError("no rendered view shows any surface")
        if prepared.full_resolution is not None and not prepared.full_resolution.all():
            per_view = torch.where(valid, logits, torch.tensor(-torch.inf)).flatten(1).amax(1)
            fine = torch.topk(per_view, min(self.pick_fine_views, len(per_view))).indices.tolist()
            prepared.fill(fine)
            logits[fine] = self.agent.pick_logits(prepared.x[fine]).cpu()
            valid = torch.from_numpy(prepared.valid)
            choosable = torch.zeros_like(valid)
            choosable[fine] = valid[fine]
            index, _, value = _masked_softmax_choice(logits, choosable)
            flat = torch.where(valid, logits.float(), torch.tensor(-torch.inf)).flatten()
            score = float(torch.exp(flat[index] - torch.logsumexp(flat, 0)))
        else:
            index, score, value = _masked_softmax_choice(logits, valid)
        _, h, w = logits.shape
        view, rest = divmod(index, h * w)
        v, u = divmod(rest, w)
        T, _ = tip_pose_at_pixel(prepared.views[view], prepared.depth_m[view], u, v, "pick", self.pick_offset_m)
        value_map = np.where(prepared.valid[view], logits[view].numpy(), np.nan).astype(np.float32)
        return PolicyAnswer(view, u, v, T, score, value, value_map, timings_s={"pick_s": time.perf_counter() - t0})

    @torch.inference_mode()
    def place(self, prepared: PreparedViews, pick_view_index: int, pick_u: int, pick_v: int) -> PolicyAnswer:
        n_views, h, w = prepared.depth_m.shape
        if not (0 <= pick_view_index < n_views and 0 <= pick_u < w and 0 <= pick_v < h):
            raise ValueError(
                f"pick view {pick_view_index} pixel ({pick_u}, {pick_v}) outside {n_views} views of {w}x{h}"
            )
        t0 = time.perf_counter()
        pick = PickChoice(pick_view_index, pick_u, pick_v, 0.0)
        prepared.fill([pick_view_index])  # the pick's crop is read at full resolution
        choice, timings = self.agent.choose_place(prepared.x, pick, full_resolution=prepared.fill)
        t1 = time.perf_counter()
        # The chosen view at full resolution over all rotations: its value map, the score, and the
        # choice itself when the search's pixel has no surface.
        logits = self.agent.place_logits_in_view(prepared.x, pick_view_index, (pick_u, pick_v), choice.view_index).cpu()
        valid = torch.from_numpy(prepared.valid[choice.view_index])
        if not bool(valid.any()):
            raise ValueError(f"place view {choice.view_index} shows no surface")
        index, score, value = _masked_softmax_choice(logits, valid[None].expand_as(logits))
        rot, rest = divmod(index, h * w)
        v, u = divmod(rest, w)
        angle = self.agent.transport.angle(rot)
        view = prepared.views[choice.view_index]
        depth_view = prepared.depth_m[choice.view_index]
        if self.refine_place:
            rot_f, v_f, u_f = refined_place_peak(torch.where(valid, logits, logits.min()), rot, v, u)
            angle = rot_f * 2.0 * math.pi / logits.shape[0]
            T, _ = tip_pose_at_pixel(view, depth_view, u_f, v_f, "place", self.place_offset_m, angle, (u, v))
        else:
            T, _ = tip_pose_at_pixel(view, depth_view, u, v, "place", self.place_offset_m, angle)
        value_map = np.where(valid.numpy(), logits.amax(0).numpy(), np.nan).astype(np.float32)
        timings = {**timings, "place_search_s": t1 - t0, "place_view_map_s": time.perf_counter() - t1}
        return PolicyAnswer(choice.view_index, u, v, T, score, value, value_map, rot, angle, timings)
