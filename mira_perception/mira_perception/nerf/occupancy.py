"""Occupancy grid for empty-space skipping: which cells of the box may hold matter."""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F

from mira_perception.nerf.rays import Box


class OccupancyGrid:
    """Boolean (nx, ny, nz) grid of cells over ``box``; starts fully occupied."""

    def __init__(self, box: Box, cell_size_m: float, device: torch.device | str = "cpu") -> None:
        if not cell_size_m > 0:
            raise ValueError(f"cell size must be positive, got {cell_size_m}")
        self.box = box
        self.cell_size_m = float(cell_size_m)
        self.shape = tuple(max(1, round(float(s / cell_size_m))) for s in box.size)
        self.device = torch.device(device)
        self.lo = torch.tensor(box.lo, dtype=torch.float32, device=self.device)
        self.cell = torch.tensor(box.size / torch.tensor(self.shape).numpy(), dtype=torch.float32, device=self.device)
        self.occupied = torch.ones(self.shape, dtype=torch.bool, device=self.device)
        # Max transmittance of training samples per cell, this update window and the previous one.
        self._seen = torch.zeros(self.shape, device=self.device)
        self._seen_before = torch.zeros(self.shape, device=self.device)
        n = self.shape
        self._strides_f = torch.tensor([float(n[1] * n[2]), float(n[2]), 1.0], device=self.device)
        self._inv_cell = 1.0 / self.cell
        self._upper = torch.tensor(self.shape, dtype=torch.float32, device=self.device)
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
        f = (points - self.lo) * self._inv_cell
        inside = ((f >= 0) & (f < self._upper)).all(dim=-1)
        return self.occupied.view(-1)[self._cell_index(f)] & inside

    def query_along_rays(self, origins: torch.Tensor, unit_directions: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """(R, K) bool: whether the points ``origins + s * unit_directions`` ((R, 3), (R, 3), (R, K))
        lie in occupied cells. A point outside the grid takes its nearest cell, so callers keep
        the samples inside the box themselves; in return the grid's coordinates are formed per
        ray, not per sample, and no inside test runs on the (R, K, 3) points."""
        f0 = (origins - self.lo) * self._inv_cell
        df = unit_directions * self._inv_cell
        return self.occupied.view(-1)[self._cell_index(torch.addcmul(f0[:, None, :], s[..., None], df[:, None, :]))]

    def _linear_index(self, points: torch.Tensor) -> torch.Tensor:
        return self._cell_index((points - self.lo) * self._inv_cell)

    def _cell_index(self, f: torch.Tensor) -> torch.Tensor:
        """Flat index of the nearest cell to grid coordinates ``f`` (..., 3), which it overwrites."""
        # Float arithmetic, one matmul for the linear index: ~3x faster on CPU than int64 per axis
        # (indices stay far below 2^24, so float32 is exact).
        f = torch.minimum(f.clamp_(min=0.0), self._upper - 1.0).floor_()
        return (f @ self._strides_f).long()

    @torch.no_grad()
    def record_visibility(self, points: torch.Tensor, transmittance: torch.Tensor) -> None:
        """Remember, per cell, the largest transmittance a training ray reached it with."""
        if points.shape[0]:
            self._seen.view(-1).scatter_reduce_(0, self._linear_index(points), transmittance, reduce="amax")

    @torch.no_grad()
    def update(
        self,
        density_fn,
        step_m: float,
        opacity_threshold: float,
        supersample: int = 2,
        relative: bool = True,
        min_visibility: float | None = None,
        prior_mask: torch.Tensor | None = None,
    ) -> None:
        """Keep the cells where a ``step_m`` step anywhere inside (max over supersample^3 points) is
        more opaque than ``opacity_threshold``. ``density_fn(shape)`` gives density at cell centres.

        relative: early on nothing is opaque yet, so the threshold is lowered to the mean opacity
        (as instant-NGP does) and the grid keeps the cells gaining density instead of emptying.
        min_visibility: also drop cells that no training ray recorded since the previous update
        (or the one before) reached with at least this transmittance: space under the table and
        inside solids, which the photometric loss cannot constrain (visibility carving).
        prior_mask: cells that start opaque by construction (the support slab); they are left out
        of the mean, which would otherwise prune every cell the fit has not grown yet."""
        s = max(1, int(supersample))
        sigma = density_fn(tuple(n * s for n in self.shape))
        if s > 1:
            sigma = F.max_pool3d(sigma[None, None], kernel_size=s)[0, 0]
        opacity = 1.0 - torch.exp(-sigma * step_m)
        learnt = opacity if prior_mask is None or bool(prior_mask.all()) else opacity[~prior_mask]
        relative_threshold = min(opacity_threshold, float(learnt.mean()))
        occupied = opacity > (relative_threshold if relative else opacity_threshold)
        if not bool(occupied.any()):  # a faint, still-forming field (a white table): never prune all
            occupied = opacity > relative_threshold
        if min_visibility is not None:
            carved = occupied & (torch.maximum(self._seen, self._seen_before) >= min_visibility)
            occupied = carved if bool(carved.any()) else occupied
        self._seen_before, self._seen = self._seen, torch.zeros_like(self._seen)
        self.occupied = occupied
        self.bounds = self.occupied_bounds()

    def with_occupied(self, occupied: torch.Tensor) -> OccupancyGrid:
        """A grid over the same cells with another occupied mask (this one is left unchanged)."""
        if tuple(occupied.shape) != self.shape:
            raise ValueError(f"mask of shape {tuple(occupied.shape)} for a grid of {self.shape}")
        grid = copy.copy(self)  # shares the read-only geometry tensors
        grid.occupied = occupied.to(device=self.device, dtype=torch.bool)
        grid.bounds = grid.occupied_bounds()
        return grid

    def boundary_centres(self) -> torch.Tensor:
        """(N, 3) centres of occupied cells with an unoccupied 26-neighbour (or on the grid's edge).
        A ray coming from empty space meets one of these first, so they bound first hits."""
        empty = F.pad((~self.occupied).float()[None, None], (1, 1, 1, 1, 1, 1), value=1.0)
        near_empty = F.max_pool3d(empty, kernel_size=3, stride=1)[0, 0] > 0
        ijk = torch.nonzero(self.occupied & near_empty).float()
        return self.lo + (ijk + 0.5) * self.cell

    def centres(self) -> torch.Tensor:
        """(N, 3) centres of all occupied cells."""
        return self.lo + (torch.nonzero(self.occupied).float() + 0.5) * self.cell
