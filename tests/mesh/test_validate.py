"""Surface validation: each defect gives an InputError that names the surface."""

from __future__ import annotations

import numpy as np
import pytest

from pneu_ros.errors import InputError
from pneu_ros.mesh import check_no_self_intersection, sphere_surface, validate_domain, validate_surface, winding_number


def test_a_good_sphere_passes() -> None:
    vertices, faces = sphere_surface(0.01, 2)
    validate_surface(vertices, faces, "ball.obj")
    check_no_self_intersection(vertices, faces, "ball.obj")


def test_open_surface() -> None:
    vertices, faces = sphere_surface(0.01, 1)
    with pytest.raises(InputError, match=r"ball.obj: not watertight \(3 boundary edges; one at \(-?\d+\.\d\d, "):
        validate_surface(vertices, faces[1:], "ball.obj")


def test_flipped_face() -> None:
    vertices, faces = sphere_surface(0.01, 1)
    faces = faces.copy()
    faces[0] = faces[0, ::-1]
    with pytest.raises(InputError, match="ball.obj: inconsistently oriented"):
        validate_surface(vertices, faces, "ball.obj")


def test_inward_surface() -> None:
    vertices, faces = sphere_surface(0.01, 1)
    with pytest.raises(InputError, match="oriented inward"):
        validate_surface(vertices, faces[:, ::-1], "ball.obj")


def test_degenerate_and_non_finite() -> None:
    vertices, faces = sphere_surface(0.01, 1)
    bad = vertices.copy()
    bad[0] = np.nan
    with pytest.raises(InputError, match="not finite"):
        validate_surface(bad, faces, "s")
    squashed = vertices.copy()
    a, b, c = faces[0]
    squashed[c] = 0.5 * (squashed[a] + squashed[b])
    with pytest.raises(InputError, match="degenerate"):
        validate_surface(squashed, faces, "s")
    with pytest.raises(InputError, match="repeated vertex"):
        validate_surface(vertices, np.vstack([faces, [[0, 0, 1]]]), "s")
    with pytest.raises(InputError, match="face indices"):
        validate_surface(vertices, faces + 1000, "s")


def test_self_intersection() -> None:
    v1, f1 = sphere_surface(0.01, 1)
    v2, f2 = sphere_surface(0.01, 1, center=(0.0113, 0.0011, 0.0007))
    vertices = np.vstack([v1, v2])
    faces = np.vstack([f1, f2 + len(v1)])
    with pytest.raises(InputError, match=r"two.obj: the surface intersects itself \(\d+ triangles involved; one at "
                                         r"\((\S+), (\S+), (\S+)\) mm\)") as raised:
        check_no_self_intersection(vertices, faces, "two.obj")
    # The place named lies where the two balls overlap (x between 1.3 and 10 mm), within a triangle.
    import re
    x = float(re.search(r"one at \((\S+),", str(raised.value)).group(1))
    assert 0.0 < x < 11.3


def test_degenerate_contact_that_aborts_tetgen_is_an_input_error() -> None:
    # Vertices of one sphere lie exactly on the other's triangles: TetGen aborts on this.
    v1, f1 = sphere_surface(0.01, 1)
    v2, f2 = sphere_surface(0.01, 1, center=(0.01, 0.0, 0.0))
    vertices = np.vstack([v1, v2])
    faces = np.vstack([f1, f2 + len(v1)])
    with pytest.raises(InputError, match="two.obj: (TetGen aborted|the surface intersects itself)"):
        check_no_self_intersection(vertices, faces, "two.obj")


def test_chamber_checks() -> None:
    outer = sphere_surface(0.01, 2)
    inside = sphere_surface(0.003, 1, center=(0.002, 0.0, 0.0))
    validate_domain(outer, [inside], "body.obj", ["c.obj"])
    with pytest.raises(InputError, match="c.obj: the chamber lies outside"):
        validate_domain(outer, [sphere_surface(0.003, 1, center=(0.05, 0.0, 0.0))], "body.obj", ["c.obj"])
    with pytest.raises(InputError, match="crosses the outer surface"):
        validate_domain(outer, [sphere_surface(0.003, 1, center=(0.009, 0.0, 0.0))], "body.obj", ["c.obj"])
    nested = sphere_surface(0.001, 1, center=(0.002, 0.0, 0.0))
    with pytest.raises(InputError, match="lies inside"):
        validate_domain(outer, [inside, nested], "body.obj", ["c0.obj", "c1.obj"])


def test_winding_number_inside_and_outside() -> None:
    vertices, faces = sphere_surface(1.0, 2)
    w = winding_number(np.array([[0.0, 0, 0], [0.5, 0.2, 0.1], [2.0, 0, 0]]), vertices, faces)
    np.testing.assert_allclose(w, [1, 1, 0], atol=1e-9)
