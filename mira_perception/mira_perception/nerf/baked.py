"""A fitted field baked into dense grids for fast rendering without gradients.

On CPU the factorised field evaluates ~7 M points/s (six 2D lookups and products per point);
a nearest-cell lookup in a dense grid runs at >100 M/s. Density is baked at a fine cell
(2 mm: finer than the fitted 4 mm voxels, so the median depth, solved inside a step, keeps
its accuracy) and set to zero outside occupied cells, so the march needs no occupancy query;
colour at a coarser cell as 8-bit RGB. 0.6 x 1.0 x 0.32 m at 2 mm is 24 M cells (48 MB as float16).

Haze: the fit prunes its occupancy grid relative to the mean opacity, so density the
photometric loss never removed can keep cells occupied and rays marching through them.
``haze_opacity`` drops, for rendering only, the occupancy cells in which no render step is more
opaque than that; their density is zeroed with them. (Measured on sim fits, README: up to 0.03
it drops almost nothing; the extra 25-46 % of the box are floaters, not faint haze.)
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from mira_perception.nerf.field import RadianceField
from mira_perception.nerf.occupancy import OccupancyGrid


class _DenseGrid:
    def __init__(self, lo: torch.Tensor, hi: torch.Tensor, cell_m: float) -> None:
        size = (hi - lo).tolist()
        self.shape = tuple(max(1, round(s / cell_m)) for s in size)
        self.lo = lo
        self.cell = (hi - lo) / torch.tensor(self.shape, dtype=torch.float32, device=lo.device)
        self._inv_cell = 1.0 / self.cell
        self._upper = torch.tensor(self.shape, dtype=torch.float32, device=lo.device) - 1.0
        n = self.shape
        # float64: a float32 flat index is exact only below 2^24 (16.8 M cells), and the density
        # grid has more; rounding there indexed one past the end. (A float64 product is also
        # faster on CPU than integer multiply-and-sum over the three columns.)
        self._strides = torch.tensor([n[1] * n[2], n[2], 1], dtype=torch.float64, device=lo.device)

    def index(self, points: torch.Tensor) -> torch.Tensor:
        f = (points - self.lo) * self._inv_cell
        cells = torch.minimum(f.clamp_(min=0.0), self._upper).floor_()
        return (cells.double() @ self._strides).long()

    def centres(self) -> torch.Tensor:
        axes = [
            self.lo[i] + (torch.arange(n, device=self.lo.device) + 0.5) * self.cell[i] for i, n in enumerate(self.shape)
        ]
        return torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1).view(-1, 3)


def _resample_mask(occupancy: OccupancyGrid, shape: tuple[int, int, int]) -> torch.Tensor:
    """The occupancy grid's cells at another resolution (nearest cell), as a bool grid."""
    occ = occupancy.occupied.float()[None, None]
    return F.interpolate(occ, size=shape, mode="nearest")[0, 0] > 0.5


def _opaque_cells(
    sigma: torch.Tensor,
    fine_shape: tuple[int, int, int],
    shape: tuple[int, int, int],
    step_m: float | None,
    opacity: float,
) -> torch.Tensor:
    """Cells of ``shape`` in which some fine cell is more opaque than ``opacity`` over one step."""
    if step_m is None or not step_m > 0.0:
        raise ValueError("haze removal needs the render step")
    peak = F.adaptive_max_pool3d(sigma.view(1, 1, *fine_shape).float(), shape)[0, 0]
    return (1.0 - torch.exp(-peak * step_m)) > opacity


class BakedField:
    """Duck-types the parts of RadianceField that rendering uses: box, lo, density, color, background."""

    def __init__(
        self,
        field: RadianceField,
        occupancy: OccupancyGrid | None,
        density_cell_m: float = 0.002,
        color_cell_m: float = 0.004,
        haze_opacity: float = 0.0,
        step_m: float | None = None,
    ) -> None:
        self.box = field.box
        self.lo, self.hi = field.lo, field.hi
        self.voxel_size_m = field.voxel_size_m
        self._field = field
        with torch.no_grad():
            self._dg = _DenseGrid(field.lo, field.hi, density_cell_m)
            sigma = field.density_on_grid(self._dg.shape).view(-1)
            if occupancy is not None and haze_opacity > 0.0:
                occupancy = occupancy.with_occupied(
                    occupancy.occupied & _opaque_cells(sigma, self._dg.shape, occupancy.shape, step_m, haze_opacity)
                )
            self.occupancy = occupancy  # the cells rendering marches through
            if occupancy is not None:
                sigma = sigma * _resample_mask(occupancy, self._dg.shape).view(-1)
            # float16 halves the memory; clamp first (its max is 65504), any step is opaque long before.
            sigma = sigma.clamp(max=3e4)
            self._sigma = sigma.half() if sigma.device.type == "cpu" else sigma
            self._cg = _DenseGrid(field.lo, field.hi, color_cell_m)
            centres = self._cg.centres()
            keep = (
                _resample_mask(occupancy, self._cg.shape).view(-1)
                if occupancy is not None
                else torch.ones(len(centres), dtype=torch.bool, device=centres.device)
            )
            rgb = torch.zeros(len(centres), 3, dtype=torch.uint8, device=centres.device)
            for i in range(0, len(centres), 1 << 20):  # colour of occupied cells only
                sel = torch.nonzero(keep[i : i + (1 << 20)]).flatten() + i
                if sel.numel():
                    rgb[sel] = (field.color(centres[sel]) * 255.0).round().to(torch.uint8)
            self._rgb = rgb

    def density(self, points: torch.Tensor) -> torch.Tensor:
        return self._sigma[self._dg.index(points)].float()

    def color(self, points: torch.Tensor) -> torch.Tensor:
        return self._rgb[self._cg.index(points)].float() * (1.0 / 255.0)

    def background(self, unit_directions: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self._field.background(unit_directions)
