import numpy as np
import pytest

from pneu_ros.errors import InputError
from pneu_ros.mesh import sphere_surface
from pneu_ros.mesh import triangle_areas
from pneu_ros.optimize.metrics import bbox_diagonal, hausdorff_distance, sample_surface, vertex_areas


def test_vertex_areas_are_a_third_of_the_one_ring() -> None:
    v, f = sphere_surface(1.0, 2)
    areas = triangle_areas(v, f)
    s = vertex_areas(v, f)
    assert s.sum() == pytest.approx(areas.sum())
    k = 7
    ring = np.any(f == k, axis=1)
    assert s[k] == pytest.approx(areas[ring].sum() / 3)


def test_identical_surfaces_have_zero_distance() -> None:
    v, f = sphere_surface(1.0, 2)
    assert hausdorff_distance(v, f, v, f, n_samples=2000) == pytest.approx(0.0, abs=1e-12)


def test_translation_gives_its_length_relative_to_the_diagonal() -> None:
    v, f = sphere_surface(0.01, 3)
    shift = 1e-4
    d = hausdorff_distance(v, f, v + [shift, 0, 0], f, n_samples=5000, relative_to=bbox_diagonal(v))
    assert 0.9 * shift / bbox_diagonal(v) < d <= shift / bbox_diagonal(v) * (1 + 1e-9)


def test_distance_is_symmetric_and_sees_a_bump_from_either_side() -> None:
    v, f = sphere_surface(1.0, 2)
    bumped = v.copy()
    bumped[0] *= 1.3
    forward = hausdorff_distance(v, f, bumped, f, n_samples=3000)
    backward = hausdorff_distance(bumped, f, v, f, n_samples=3000)
    assert forward == pytest.approx(backward, rel=1e-6)
    assert forward == pytest.approx(0.3, rel=0.05)


def test_samples_lie_on_the_triangles_and_repeat_with_the_seed() -> None:
    v, f = sphere_surface(1.0, 1)
    a = sample_surface(v, f, 500, seed=4)
    b = sample_surface(v, f, 500, seed=4)
    np.testing.assert_array_equal(a, b)
    assert len(a) == len(v) + 500
    assert np.all(np.linalg.norm(a, axis=1) <= 1.0 + 1e-12)


def test_relative_to_must_be_positive() -> None:
    v, f = sphere_surface(1.0, 1)
    with pytest.raises(InputError, match="relative_to"):
        hausdorff_distance(v, f, v, f, n_samples=10, relative_to=0.0)
