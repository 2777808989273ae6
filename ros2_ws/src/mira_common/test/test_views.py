"""Views: pixels to base_link points, one at a time or as arrays."""

import numpy as np
import pytest

from mira_common.views import orthographic_view, perspective_view


@pytest.mark.parametrize("make_view", [orthographic_view, perspective_view])
def test_arrays_of_pixels_unproject_like_single_pixels(make_view):
    view = make_view(np.deg2rad(20), np.deg2rad(-15), width=40, height=20, pixel_size_m=0.01)
    rng = np.random.default_rng(0)
    u, v, d = rng.uniform(0, 40, (4, 5)), rng.uniform(0, 20, (4, 5)), rng.uniform(0.3, 0.7, (4, 5))
    points = view.pixel_to_point(u, v, d)
    assert points.shape == (4, 5, 3)
    for i in np.ndindex(4, 5):
        single = view.pixel_to_point(float(u[i]), float(v[i]), float(d[i]))
        assert single.shape == (3,) and np.allclose(points[i], single)
        assert view.point_to_pixel(single) == pytest.approx((u[i], v[i], d[i]))
    # A scalar depth broadcasts over the pixels.
    assert np.allclose(view.pixel_to_point(u, v, 0.5), view.pixel_to_point(u, v, np.full_like(u, 0.5)))
