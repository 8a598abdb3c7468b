import numpy as np
import pytest

from pneu_ros.errors import InputError
from pneu_ros.optimize.distance_colours import (FAR_COLOUR, NEAR_COLOUR, NO_TARGET_COLOUR, distance_colours,
                                                surface_marker_arrays, triangle_list)

# A unit square in z = 0 made of two triangles, m.
SQUARE = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
SQUARE_FACES = np.array([[0, 1, 2], [0, 2, 3]])


def test_colours_run_from_blue_at_zero_to_red_at_full_scale_and_clip_beyond() -> None:
    colours = distance_colours([0.0, 0.0025, 0.005, 0.05], full_scale=0.005)
    assert colours.shape == (4, 4)
    np.testing.assert_allclose(colours[0], NEAR_COLOUR)
    np.testing.assert_allclose(colours[1], [0.5, 0.0, 0.5, 1.0])
    np.testing.assert_allclose(colours[2], FAR_COLOUR)
    np.testing.assert_allclose(colours[3], FAR_COLOUR)
    assert NEAR_COLOUR == (0.0, 0.0, 1.0, 1.0) and FAR_COLOUR == (1.0, 0.0, 0.0, 1.0)


@pytest.mark.parametrize("full_scale", [0.0, -1e-3, float("nan"), float("inf")])
def test_full_scale_must_be_a_positive_distance(full_scale: float) -> None:
    with pytest.raises(InputError, match="marker_full_scale"):
        distance_colours([0.0], full_scale)
    with pytest.raises(InputError, match="marker_full_scale"):
        surface_marker_arrays(SQUARE, SQUARE_FACES, None, full_scale)


def test_triangle_list_gives_each_triangle_its_corners_in_order() -> None:
    colours = np.arange(16, dtype=float).reshape(4, 4)
    points, point_colours = triangle_list(SQUARE, SQUARE_FACES, colours)
    assert points.shape == (6, 3) and point_colours.shape == (6, 4)
    for k, face in enumerate(SQUARE_FACES):
        for corner in range(3):
            np.testing.assert_array_equal(points[3 * k + corner], SQUARE[face[corner]])
            np.testing.assert_array_equal(point_colours[3 * k + corner], colours[face[corner]])


def test_triangle_list_refuses_bad_shapes_and_indices() -> None:
    with pytest.raises(InputError, match="vertex_colours"):
        triangle_list(SQUARE, SQUARE_FACES, np.ones((3, 4)))
    with pytest.raises(InputError, match="faces"):
        triangle_list(SQUARE, [[0, 1, 4]], np.ones((4, 4)))


def test_surface_on_its_target_is_blue_and_lifted_by_full_scale_is_red() -> None:
    lifted = SQUARE + [0.0, 0.0, 0.005]
    points, colours = surface_marker_arrays(SQUARE, SQUARE_FACES, SQUARE, full_scale=0.005)
    assert points.shape == (6, 3) and colours.shape == (6, 4)
    np.testing.assert_allclose(colours, np.tile(NEAR_COLOUR, (6, 1)), atol=1e-9)
    points, colours = surface_marker_arrays(lifted, SQUARE_FACES, SQUARE, full_scale=0.005)
    np.testing.assert_array_equal(points, lifted[SQUARE_FACES.reshape(-1)])
    np.testing.assert_allclose(colours, np.tile(FAR_COLOUR, (6, 1)), atol=1e-9)


def test_distance_is_to_the_target_surface_not_its_vertex() -> None:
    # One corner slid along the target's plane: its vertex moved, its distance to the surface did not.
    slid = SQUARE.copy()
    slid[2] = [0.5, 0.5, 0.0]
    raised = SQUARE.copy()
    raised[2, 2] = 0.001  # one corner 1 mm off the target: a fifth of the way to red
    _, on_plane = surface_marker_arrays(slid, SQUARE_FACES, SQUARE, full_scale=0.005)
    np.testing.assert_allclose(on_plane, np.tile(NEAR_COLOUR, (6, 1)), atol=1e-9)
    _, colours = surface_marker_arrays(raised, SQUARE_FACES, SQUARE, full_scale=0.005)
    corner = SQUARE_FACES.reshape(-1) == 2
    np.testing.assert_allclose(colours[corner], np.tile([0.2, 0.0, 0.8, 1.0], (corner.sum(), 1)), atol=1e-9)
    np.testing.assert_allclose(colours[~corner], np.tile(NEAR_COLOUR, ((~corner).sum(), 1)), atol=1e-9)


def test_without_a_target_every_point_is_the_neutral_colour() -> None:
    points, colours = surface_marker_arrays(SQUARE, SQUARE_FACES, None)
    assert points.shape == (6, 3)
    np.testing.assert_array_equal(colours, np.tile(NO_TARGET_COLOUR, (6, 1)))
