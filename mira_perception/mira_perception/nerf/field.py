"""A plane-factorised radiance field (TensoRF's vector-matrix decomposition) for a tabletop box.

Each quantity is a sum over the three axis pairs of (plane feature) x (line feature along the
third axis). Density is the plain sum of those products (no MLP); colour is a linear map of the
product features followed by a sigmoid. All lookups are 2D ``F.grid_sample`` calls: on CPU its
2D kernel is vectorised and multithreaded while the 3D one runs a batch on a single core
(shared/NERF_CPU_NOTES.md), and a per-sample MLP is far too slow there. Colour is
view-independent, which suits a matte tabletop; the background seen past the box is a small
learnt environment map over directions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from mira_perception.nerf.rays import Box

# (plane axes, line axis): xy-plane x z-line, xz x y, yz x x.
_PAIRS = ((0, 1, 2), (0, 2, 1), (1, 2, 0))
# Below this many points per thread, splitting a lookup costs more than it gains.
_MIN_POINTS_PER_THREAD = 2048


@dataclass
class FieldConfig:
    box: Box = field(default_factory=Box)
    # Per axis pair. grid_sample's cost grows faster than linearly with channels on CPU. Density
    # has 8: with 4 the tilted parts' faces came out soft (README, NeRF: object depth 4.4 -> 3.3 mm
    # in 60 s fits of the bench scenes, the tilted scene 5.5 -> 3.5 mm); 12 cost too many iterations.
    density_components: int = 8
    color_components: int = 4
    init_opacity: float = 1e-3  # opacity of one voxel-length step at initialisation
    env_map_size: tuple[int, int] = (8, 16)  # (elevation, azimuth) cells of the background
    # Known support plane (the cell's table top, base_link z in m): the field starts with an
    # opaque slab below it, so every ray first ends on the table and the fit only has to grow
    # the parts above it. Without it a 20 s fit sometimes explained the images with a haze under
    # the box top instead (measured: 16-83 % of top-down pixels hit, 4-158 mm depth error). None: off.
    support_plane_z_m: float | None = 0.0
    support_opacity: float = 0.99  # opacity of one coarse voxel inside the slab at initialisation


def grid_shape(box: Box, voxel_size_m: float) -> tuple[int, int, int]:
    """Number of grid points per axis (x, y, z) so that neighbours are ~voxel_size_m apart."""
    if not voxel_size_m > 0:
        raise ValueError(f"voxel size must be positive, got {voxel_size_m}")
    return tuple(max(2, round(float(s / voxel_size_m)) + 1) for s in box.size)


def lookup_bilinear(table: torch.Tensor, coords: torch.Tensor) -> torch.Tensor:
    """(1, C, H, W) table at (N, 2) normalised (x, y) coordinates -> (C, N), bilinear, border
    padding. On the CPU, ``grid_sample`` runs each batch entry on one core, forward and backward,
    so the points are split into one batch entry per thread over the same (expanded) table."""
    n = coords.shape[0]
    parts = max(1, min(torch.get_num_threads(), n // _MIN_POINTS_PER_THREAD)) if coords.device.type == "cpu" else 1
    pad = (-n) % parts
    if pad:
        coords = torch.cat([coords, coords.new_zeros(pad, 2)])
    grid = coords.view(parts, 1, (n + pad) // parts, 2)
    out = F.grid_sample(
        table.expand(parts, -1, -1, -1), grid, mode="bilinear", padding_mode="border", align_corners=True
    )
    return out.squeeze(2).transpose(0, 1).reshape(table.shape[1], n + pad)[:, :n]


class RadianceField(nn.Module):
    def __init__(self, config: FieldConfig, voxel_size_m: float, generator: torch.Generator | None = None) -> None:
        super().__init__()
        self.config = config
        self.box = config.box
        self.voxel_size_m = float(voxel_size_m)
        self.register_buffer("lo", torch.tensor(self.box.lo, dtype=torch.float32))
        self.register_buffer("hi", torch.tensor(self.box.hi, dtype=torch.float32))
        n = grid_shape(self.box, voxel_size_m)
        cd, cc = config.density_components, config.color_components

        def planes(c: int, scale: float) -> nn.ParameterList:
            return nn.ParameterList(
                nn.Parameter(scale * torch.randn(1, c, n[b], n[a], generator=generator)) for a, b, _ in _PAIRS
            )

        def lines(c: int) -> nn.ParameterList:
            # Lines start at one so that early on every plane gets the full gradient.
            return nn.ParameterList(nn.Parameter(torch.ones(1, c, n[k], 1)) for _, _, k in _PAIRS)

        self.density_planes = planes(cd, 0.02)
        self.density_lines = lines(cd)
        self.color_planes = planes(cc, 0.1)
        self.color_lines = lines(cc)
        self.color_basis = nn.Linear(3 * cc, 3)
        # nn.Linear's default draws from the global RNG: a fit's outcome would not follow its seed.
        with torch.no_grad():
            bound = 1.0 / math.sqrt(3 * cc)
            self.color_basis.weight.uniform_(-bound, bound, generator=generator)
            self.color_basis.bias.uniform_(-bound, bound, generator=generator)
        # density = softplus(raw - shift) * scale, scale fixed at the first (coarsest) voxel size:
        # raw = 0 gives init_opacity over one such voxel, and upsampling keeps the function.
        self.density_scale = 1.0 / self.voxel_size_m
        target = -math.log1p(-config.init_opacity)
        self.density_shift = -math.log(math.expm1(target))
        self.env_map = nn.Parameter(torch.zeros(1, 3, *config.env_map_size))
        if config.support_plane_z_m is not None:
            self._init_support_slab(config.support_plane_z_m, config.support_opacity, n)

    @torch.no_grad()
    def _init_support_slab(self, plane_z_m: float, opacity: float, n: tuple[int, int, int]) -> None:
        """Density component 0 of the xy-plane x z-line pair becomes a slab: plane 1 everywhere,
        line ``raw`` at the z grid points under ``plane_z_m`` and 0 above (interpolation puts the
        half-way point within one coarse voxel of the plane)."""
        z = torch.linspace(self.box.lo[2], self.box.hi[2], n[2])
        target = -math.log1p(-opacity)  # optical depth of one voxel
        raw = self.density_shift + math.log(math.expm1(target))
        self.density_planes[0][:, 0] = 1.0
        line = self.density_lines[0]
        line[:, 0, :, 0] = torch.where(z <= plane_z_m, torch.full_like(z, raw), torch.zeros_like(z))

    def support_mask(self, shape: tuple[int, int, int]) -> torch.Tensor | None:
        """(nx, ny, nz) bool: cells of a ``shape`` grid over the box lying under the support plane."""
        plane = self.config.support_plane_z_m
        if plane is None:
            return None
        centres_z = self.box.lo[2] + (torch.arange(shape[2], dtype=torch.float32) + 0.5) / shape[2] * self.box.size[2]
        return (centres_z <= plane).view(1, 1, -1).expand(shape).to(self.lo.device)

    # -- lookups ---------------------------------------------------------------------------
    def normalize(self, points: torch.Tensor) -> torch.Tensor:
        return (points - self.lo) / (self.hi - self.lo) * 2.0 - 1.0

    @staticmethod
    def _products(planes, lines, x: torch.Tensor) -> list[torch.Tensor]:
        """Per axis pair, (C, N) plane x line features at normalised points x (N, 3)."""
        n = x.shape[0]
        if n == 0:
            return [x.new_zeros(plane.shape[1], 0) for plane in planes]
        zeros = torch.zeros(n, device=x.device, dtype=x.dtype)
        out = []
        for (a, b, k), plane, line in zip(_PAIRS, planes, lines):
            p = lookup_bilinear(plane, x[:, (a, b)])
            q = lookup_bilinear(line, torch.stack([zeros, x[:, k]], dim=1))
            out.append(p * q)
        return out

    def density(self, points: torch.Tensor) -> torch.Tensor:
        """(N, 3) base_link points inside the box -> (N,) density in 1/m."""
        x = self.normalize(points)
        raw = torch.stack([f.sum(dim=0) for f in self._products(self.density_planes, self.density_lines, x)]).sum(0)
        return F.softplus(raw - self.density_shift) * self.density_scale

    def color(self, points: torch.Tensor) -> torch.Tensor:
        """(N, 3) points -> (N, 3) RGB in [0, 1]."""
        x = self.normalize(points)
        feats = torch.cat(self._products(self.color_planes, self.color_lines, x), dim=0)
        return torch.sigmoid(self.color_basis(feats.t()))

    def background(self, unit_directions: torch.Tensor) -> torch.Tensor:
        """(R, 3) unit directions -> (R, 3) RGB of what lies beyond the box."""
        d = unit_directions
        azimuth = torch.atan2(d[:, 1], d[:, 0]) / math.pi
        elevation = torch.asin(d[:, 2].clamp(-1.0, 1.0)) / (math.pi / 2)
        c = lookup_bilinear(self.env_map, torch.stack([azimuth, elevation], dim=1))
        return torch.sigmoid(c.t())

    # -- whole-grid evaluation (occupancy) ---------------------------------------------------
    @torch.no_grad()
    def density_on_grid(self, shape: tuple[int, int, int]) -> torch.Tensor:
        """Density at the centres of a (nx, ny, nz) cell grid over the box, by outer products."""
        device = self.lo.device
        centres = [
            (torch.arange(s, device=device, dtype=torch.float32) + 0.5) / s * 2.0 - 1.0 for s in shape
        ]  # normalised coordinates per axis
        raw = torch.zeros(shape, device=device)
        for (a, b, k), plane, line in zip(_PAIRS, self.density_planes, self.density_lines):
            ga, gb = torch.meshgrid(centres[a], centres[b], indexing="xy")  # (n_b, n_a)
            p = lookup_bilinear(plane, torch.stack([ga, gb], dim=-1).view(-1, 2)).view(-1, *ga.shape)  # (C,nb,na)
            q = lookup_bilinear(line, torch.stack([torch.zeros_like(centres[k]), centres[k]], dim=1))  # (C,nk)
            prod = torch.einsum("cba,ck->abk", p, q)  # axes (a, b, k)
            order = np.argsort((a, b, k))  # permute (a, b, k) -> (x, y, z)
            raw += prod.permute(*order.tolist())
        return F.softplus(raw - self.density_shift) * self.density_scale

    # -- coarse to fine ----------------------------------------------------------------------
    @torch.no_grad()
    def upsample(self, voxel_size_m: float) -> None:
        """Resample every plane and line to a finer grid (new Parameters: rebuild the optimiser)."""
        n = grid_shape(self.box, voxel_size_m)
        for plist in (self.density_planes, self.color_planes):
            for i, (a, b, _) in enumerate(_PAIRS):
                plist[i] = nn.Parameter(
                    F.interpolate(plist[i].data, size=(n[b], n[a]), mode="bilinear", align_corners=True)
                )
        for llist in (self.density_lines, self.color_lines):
            for i, (_, _, k) in enumerate(_PAIRS):
                llist[i] = nn.Parameter(
                    F.interpolate(llist[i].data, size=(n[k], 1), mode="bilinear", align_corners=True)
                )
        self.voxel_size_m = float(voxel_size_m)

    def total_variation(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean squared difference of neighbouring plane entries, (density, colour): smooths the
        planes where few rays constrain them (the box's edges), where the factorisation otherwise
        smears streaks along whole rows."""

        def tv(planes: nn.ParameterList) -> torch.Tensor:
            terms = [
                ((p[..., 1:, :] - p[..., :-1, :]) ** 2).mean() + ((p[..., 1:] - p[..., :-1]) ** 2).mean()
                for p in planes
            ]
            return torch.stack(terms).sum()

        return tv(self.density_planes), tv(self.color_planes)

    def parameter_groups(self, lr_grid: float, lr_basis: float) -> list[dict]:
        grids = [*self.density_planes, *self.density_lines, *self.color_planes, *self.color_lines]
        return [
            {"params": grids, "lr": lr_grid},
            {"params": [*self.color_basis.parameters(), self.env_map], "lr": lr_basis},
        ]
