"""Occupancy grid for empty-space skipping: which cells of the box may hold matter."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from mira_perception.nerf.rays import Box


class OccupancyGrid:
    """Boolean (nx, ny, nz) grid of cells over ``box``; starts fully occupied."""

    def __init__(self, box: Box, cell_size_m: float, device: torch.device | str = "cpu") -> None:
        if not cell_size_m > 0:
            raise ValueError(f"cell size must be positive, got {cell_size_m}")
        self.box = box
        self.shape = tuple(max(1, round(float(s / cell_size_m))) for s in box.size)
        self.device = torch.device(device)
        self.lo = torch.tensor(box.lo, dtype=torch.float32, device=self.device)
        self.cell = torch.tensor(box.size / torch.tensor(self.shape).numpy(), dtype=torch.float32, device=self.device)
        self.occupied = torch.ones(self.shape, dtype=torch.bool, device=self.device)
        n = self.shape
        self._strides = torch.tensor([n[1] * n[2], n[2], 1], device=self.device)
        self.bounds: Box | None = box

    @property
    def fraction(self) -> float:
        return float(self.occupied.float().mean())

    def occupied_bounds(self) -> Box | None:
        """Tight box around the occupied cells (None if there are none): rays are marched only
        through it, which on a tabletop cuts most of the empty volume above the parts."""
        if not bool(self.occupied.any()):
            return None
        lo, hi = [], []
        for axis in range(3):
            other = tuple(a for a in range(3) if a != axis)
            idx = torch.nonzero(self.occupied.any(dim=other)).flatten()
            lo.append(self.box.lo[axis] + float(idx.min()) * float(self.cell[axis]))
            hi.append(self.box.lo[axis] + float(idx.max() + 1) * float(self.cell[axis]))
        return Box(tuple(lo), tuple(hi))

    def query(self, points: torch.Tensor) -> torch.Tensor:
        """(..., 3) points -> (...) bool; points outside the box are unoccupied."""
        ijk = torch.floor((points - self.lo) / self.cell).long()
        upper = torch.tensor(self.shape, device=points.device)
        inside = ((ijk >= 0) & (ijk < upper)).all(dim=-1)
        lin = (ijk.clamp(min=0).minimum(upper - 1) * self._strides).sum(dim=-1)
        return self.occupied.view(-1)[lin] & inside

    @torch.no_grad()
    def update(self, density_fn, step_m: float, opacity_threshold: float, supersample: int = 2) -> None:
        """Keep the cells where a ``step_m`` step anywhere inside (max over supersample^3 points) is
        more opaque than ``opacity_threshold``. ``density_fn(shape)`` gives density at cell centres."""
        s = max(1, int(supersample))
        sigma = density_fn(tuple(n * s for n in self.shape))
        if s > 1:
            sigma = F.max_pool3d(sigma[None, None], kernel_size=s)[0, 0]
        opacity = 1.0 - torch.exp(-sigma * step_m)
        # Early on nothing is opaque yet: compare with the mean instead (as instant-NGP does), so
        # the grid keeps the cells that are gaining density instead of emptying itself.
        threshold = min(opacity_threshold, float(opacity.mean()))
        self.occupied = opacity > threshold
        self.bounds = self.occupied_bounds()
