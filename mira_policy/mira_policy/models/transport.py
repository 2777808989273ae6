"""E_place: pick-conditioned placing by the Transport operation (Zeng et al., Transporter Networks).

A disc of query features around the pick pixel in the pick view is rotated about the view axis
into ``n_rotations`` kernels and cross-correlated with the key features of every place view:
``logits[v, r, y, x] = sum_{c, d} K_r[c, d] * F_v[c, (y, x) + d]``. Bin ``r`` means the picked
object turns by ``theta_r = 2 pi r / n_rotations`` about the place view's +z axis (image u toward v).

Correlation runs in the Fourier domain with the channel sum done on the spectra, so its cost is one
inverse FFT per (view, rotation), independent of the feature width. Inference is coarse-to-fine:
all views x rotations at ``coarse_factor`` lower resolution (average-pooled features, pooled
crop), then full resolution only for the best ``fine_pairs`` (view, rotation) pairs.

With ``coarse_networks`` the coarse pass has query and key networks of its own. Sharing them, the
full-resolution loss drowns the coarse one (its correlations sum ~16 times more pixels): with 10
demonstrations the coarse values ranked the demonstrated place view ~80th of 121 even on the
training scenes, while the same weights trained on the coarse loss alone ranked it first within
300 steps. Weighting the coarse loss up instead (x4) ranks the views but spoils the rotation the
full-resolution pass finds (90 and 180 deg confusions: the stand's and the fixture's square
outlines). Separate networks let each pass learn its own job: the coarse one which view and
roughly where, the full-resolution one the pixel and the rotation.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from mira_policy.models.fcn import FCN, FCNConfig


@dataclass(frozen=True)
class TransportConfig:
    fcn: FCNConfig = field(default_factory=lambda: FCNConfig(out_channels=8, base_width=8, levels=3))
    crop_radius_px: int = 32  # kernel is (2r+1)^2 at full resolution, masked to a disc
    n_rotations: int = 36
    coarse_factor: int = 4  # resolution divisor of the first, exhaustive search pass
    coarse_networks: bool = False  # the coarse pass has its own query and key networks (module doc)


@dataclass(frozen=True)
class PlaceChoice:
    view_index: int
    u: int
    v: int
    rotation_bin: int
    angle_rad: float
    value: float


def rotation_angle_rad(rotation_bin: int, n_rotations: int) -> float:
    """The turn of rotation bin ``rotation_bin`` of ``n_rotations`` (image u toward v)."""
    return 2.0 * math.pi * rotation_bin / n_rotations


def _fast_size(n: int) -> int:
    """Smallest m >= n whose prime factors are 2, 3, 5 (quick FFT sizes)."""
    m = n
    while True:
        k = m
        for p in (2, 3, 5):
            while k % p == 0:
                k //= p
        if k == 1:
            return m
        m += 1


def fft_correlate(features: torch.Tensor, kernels: torch.Tensor) -> torch.Tensor:
    """(B, C, H, W) features, (R, C, k, k) kernels (k odd) -> (B, R, H, W), zero padded "same" output.

    Equals ``F.conv2d(features, kernels, padding=k // 2)`` (conv2d is cross-correlation).
    """
    spec_f, spec_k, shape = _spectra(features, kernels)
    return _inverse(torch.einsum("bcf,rcf->brf", spec_f, spec_k.conj()), shape, features.shape[-2:], kernels.shape[-1])


def _fft_shape(hw: tuple[int, int], k: int) -> tuple[int, int]:
    if k % 2 != 1:
        raise ValueError("kernels must be square with an odd size")
    # Circular correlation equals the linear one when the period is at least H + k // 2.
    return _fast_size(hw[0] + k // 2), _fast_size(hw[1] + k // 2)


def _spectrum(x: torch.Tensor, shape: tuple[int, int]) -> torch.Tensor:
    return torch.fft.rfft2(x.float(), s=shape).flatten(-2)


def _spectra(features: torch.Tensor, kernels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, tuple[int, int]]:
    if kernels.shape[-2] != kernels.shape[-1]:
        raise ValueError("kernels must be square with an odd size")
    shape = _fft_shape(tuple(features.shape[-2:]), kernels.shape[-1])
    return _spectrum(features, shape), _spectrum(kernels, shape), shape


def _inverse(spec: torch.Tensor, shape: tuple[int, int], out_hw: tuple[int, int], k: int) -> torch.Tensor:
    corr = torch.fft.irfft2(spec.unflatten(-1, (shape[0], shape[1] // 2 + 1)), s=shape)
    half = k // 2
    return torch.roll(corr, shifts=(half, half), dims=(-2, -1))[..., : out_hw[0], : out_hw[1]]


def rotated_crops(
    features: torch.Tensor, center_uv: tuple[float, float], radius: int, n_rotations: int, step_px: float = 1.0
) -> torch.Tensor:
    """(1, C, H, W) feature map -> (R, C, 2r+1, 2r+1) kernels K_r(d) = F(center + R(-theta_r) d step), disc-masked.

    ``center_uv`` and ``step_px`` are in the pixels of ``features``; bilinear sampling, zeros outside.
    """
    _, c, h, w = features.shape
    device = features.device
    offsets = torch.arange(-radius, radius + 1, device=device, dtype=torch.float32) * step_px
    dv, du = torch.meshgrid(offsets, offsets, indexing="ij")
    angles = torch.arange(n_rotations, device=device, dtype=torch.float32) * (2.0 * math.pi / n_rotations)
    cos, sin = torch.cos(angles)[:, None, None], torch.sin(angles)[:, None, None]
    # R(-theta) (du, dv): the kernel shows the crop turned by +theta.
    su = center_uv[0] + cos * du + sin * dv
    sv = center_uv[1] - sin * du + cos * dv
    grid = torch.stack([(2.0 * su + 1.0) / w - 1.0, (2.0 * sv + 1.0) / h - 1.0], dim=-1)  # align_corners=False
    crops = F.grid_sample(features.expand(n_rotations, c, h, w), grid, mode="bilinear", align_corners=False)
    disc = (du**2 + dv**2 <= (radius * step_px + 0.5) ** 2).to(crops.dtype)
    return crops * disc


class TransportNet(nn.Module):
    """Query FCN on the pick view, key FCN on the place views, correlated over rotations."""

    def __init__(self, config: TransportConfig = TransportConfig()):
        super().__init__()
        if config.crop_radius_px < 1 or config.n_rotations < 1 or config.coarse_factor < 1:
            raise ValueError("crop_radius_px, n_rotations and coarse_factor must be >= 1")
        self.config = config
        self.query = FCN(config.fcn)
        self.key = FCN(config.fcn)
        self.coarse_query = FCN(config.fcn) if config.coarse_networks else None
        self.coarse_key = FCN(config.fcn) if config.coarse_networks else None

    @property
    def coarse_query_net(self) -> nn.Module:
        """The network whose features make the coarse kernels (the query's unless ``coarse_networks``)."""
        return self.query if self.coarse_query is None else self.coarse_query

    @property
    def coarse_key_net(self) -> nn.Module:
        return self.key if self.coarse_key is None else self.coarse_key

    @property
    def coarse_radius(self) -> int:
        return max(1, math.ceil(self.config.crop_radius_px / self.config.coarse_factor))

    def angle(self, rotation_bin: int) -> float:
        return rotation_angle_rad(rotation_bin, self.config.n_rotations)

    def kernels(self, query_features: torch.Tensor, pick_uv: tuple[int, int], coarse: bool = False) -> torch.Tensor:
        """(1, C, H, W) query features of the pick view -> (R, C, k, k) kernels at full or coarse resolution."""
        cfg = self.config
        if not coarse:
            return rotated_crops(
                query_features, (float(pick_uv[0]), float(pick_uv[1])), cfg.crop_radius_px, cfg.n_rotations
            )
        s = cfg.coarse_factor
        pooled = F.avg_pool2d(query_features, s, ceil_mode=True)
        # Coarse pixel j covers fine pixels s j .. s j + s - 1, centre s j + (s - 1) / 2.
        center = ((pick_uv[0] - (s - 1) / 2.0) / s, (pick_uv[1] - (s - 1) / 2.0) / s)
        return rotated_crops(pooled, center, self.coarse_radius, cfg.n_rotations)

    def coarse_keys(self, key_features: torch.Tensor) -> torch.Tensor:
        return F.avg_pool2d(key_features, self.config.coarse_factor, ceil_mode=True)

    def forward(
        self, pick_view: torch.Tensor, pick_uv: tuple[int, int], place_views: torch.Tensor, coarse: bool = False
    ) -> torch.Tensor:
        """Training/exhaustive path: (1, C, H, W), (u, v), (B, C, H, W) -> (B, R, H, W) logits (coarse: H/s, W/s)."""
        if coarse:
            kernels = self.kernels(self.coarse_query_net(pick_view), pick_uv, coarse=True)
            return fft_correlate(self.coarse_keys(self.coarse_key_net(place_views)), kernels)
        return fft_correlate(self.key(place_views), self.kernels(self.query(pick_view), pick_uv))

    @torch.no_grad()
    def coarse_scores(self, kernels_coarse: torch.Tensor, key_features: torch.Tensor, view_batch: int) -> torch.Tensor:
        """(V, R) best coarse value of each (place view, rotation) pair, on the CPU; ``key_features``
        at full resolution, from ``coarse_key_net``."""
        best = torch.empty(key_features.shape[0], kernels_coarse.shape[0])
        for i in range(0, key_features.shape[0], view_batch):
            coarse = fft_correlate(self.coarse_keys(key_features[i : i + view_batch]), kernels_coarse)
            best[i : i + view_batch] = coarse.flatten(-2).amax(-1).cpu()
        return best

    def best_coarse_views(
        self, kernels_coarse: torch.Tensor, coarse_key_features: torch.Tensor, k: int, view_batch: int
    ) -> list[int]:
        """Indices of the ``k`` views with the highest coarse value (any rotation), best first."""
        best = self.coarse_scores(kernels_coarse, coarse_key_features, view_batch).amax(1)
        return torch.topk(best, min(k, len(best))).indices.tolist()

    @torch.inference_mode()
    def search(
        self,
        kernels_fine: torch.Tensor,
        kernels_coarse: torch.Tensor,
        key_features: torch.Tensor,
        fine_pairs: int = 24,
        view_batch: int = 11,
        timings_s: dict[str, float] | None = None,
        coarse_key_features: torch.Tensor | None = None,
    ) -> PlaceChoice:
        """Coarse-to-fine argmax over (view, pixel, rotation) given (V, C, H, W) key features (and
        those of ``coarse_key_net`` where it is another network).

        ``fine_pairs >= V * R`` makes it exhaustive at full resolution. Stage times go to ``timings_s``.
        """
        t0 = time.perf_counter()
        n_views, _, h, w = key_features.shape
        n_rot = kernels_fine.shape[0]
        if fine_pairs < n_views * n_rot:
            coarse_keys = key_features if coarse_key_features is None else coarse_key_features
            best = self.coarse_scores(kernels_coarse, coarse_keys, view_batch)
            pairs = torch.topk(best.flatten(), fine_pairs).indices
        else:
            pairs = torch.arange(n_views * n_rot)
        t1 = time.perf_counter()
        views, rots = pairs // n_rot, pairs % n_rot
        # Spectra once per distinct view and per rotation; one inverse FFT per candidate pair.
        distinct, slot = torch.unique(views, return_inverse=True)
        shape = _fft_shape((h, w), kernels_fine.shape[-1])
        spec_k = _spectrum(kernels_fine, shape)
        dev = key_features.device
        spec_f = torch.cat(
            [
                _spectrum(key_features[distinct[i : i + view_batch].to(dev)], shape)
                for i in range(0, len(distinct), view_batch)
            ]
        )
        best_value, best_index = -math.inf, (0, 0, 0)
        for start in range(0, len(pairs), view_batch):
            sv, pr = slot[start : start + view_batch], rots[start : start + view_batch]
            spec = (spec_f[sv.to(spec_f.device)] * spec_k[pr.to(spec_k.device)].conj()).sum(1)
            out = _inverse(spec, shape, (h, w), kernels_fine.shape[-1]).flatten(-2).cpu()
            value, flat = out.max(-1)
            j = int(value.argmax())
            if float(value[j]) > best_value:
                best_value = float(value[j])
                best_index = (int(views[start + j]), int(pr[j]), int(flat[j]))
        if timings_s is not None:
            timings_s["place_search_coarse"] = t1 - t0
            timings_s["place_search_fine"] = time.perf_counter() - t1
        view, rot, flat = best_index
        return PlaceChoice(view, flat % w, flat // w, rot, self.angle(rot), best_value)
