import torch

from mira_perception.nerf.baked import _DenseGrid


def test_dense_grid_index_is_exact_beyond_float32_integers():
    # 0.6 x 1.0 x 0.32 m at 2 mm: 24 M cells, more than float32 counts exactly (2^24 = 16.8 M)
    lo, hi = torch.tensor([0.2, -0.5, -0.02]), torch.tensor([0.8, 0.5, 0.3])
    grid = _DenseGrid(lo, hi, 0.002)
    n = grid.shape[0] * grid.shape[1] * grid.shape[2]
    assert n > 2**24
    # every cell's centre maps to its own index, the far corner included, and outside points clamp
    g = torch.Generator().manual_seed(0)
    cells = torch.stack([torch.randint(0, s, (20000,), generator=g) for s in grid.shape], dim=1)
    cells[0] = torch.tensor(grid.shape) - 1
    centres = lo + (cells.float() + 0.5) * grid.cell
    expected = (cells[:, 0] * grid.shape[1] + cells[:, 1]) * grid.shape[2] + cells[:, 2]
    assert torch.equal(grid.index(centres.clone()), expected)
    outside = torch.stack([hi + 0.1, lo - 0.1])
    assert grid.index(outside).tolist() == [n - 1, 0]
