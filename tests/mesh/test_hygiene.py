"""Input hygiene: seam welding, unused vertices, quads, and sizes that say the units are wrong."""

from __future__ import annotations

import numpy as np
import pytest

from pneu_ros.errors import InputError
from pneu_ros.mesh import read_surface, sphere_surface, validate_surface
from pneu_ros.mesh.hygiene import check_design_scale, clean_design_surfaces


def _split_seam(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The surface with every vertex of the half-space x > 0 duplicated for the faces with y > 0,
    as a UV seam stores it: the same shape, open as a mesh along y = 0."""
    centroid = vertices[faces].mean(axis=1)
    seam_side = centroid[:, 1] > 0
    duplicated = np.flatnonzero(vertices[:, 0] > 0)
    copy_of = np.full(len(vertices), -1)
    copy_of[duplicated] = len(vertices) + np.arange(len(duplicated))
    split = faces.copy()
    moved = split[seam_side]
    moved = np.where(copy_of[moved] >= 0, copy_of[moved], moved)
    split[seam_side] = moved
    return np.vstack([vertices, vertices[duplicated]]), split


def test_seam_duplicates_are_welded_in_rest_and_targets_alike() -> None:
    vertices, faces = sphere_surface(0.02, 3)
    rest, split = _split_seam(vertices, faces)
    with pytest.raises(InputError, match=r"not watertight \(\d+ boundary edges; one at \("):
        validate_surface(rest, split, "seamed.obj")
    target = rest * np.array([1.0, 1.0, 1.3])  # stretched along z; the seam stays shut
    cleaned, cleaned_faces, (cleaned_target,), cleaning = clean_design_surfaces(rest, split, [target])
    assert cleaning.welded_vertices == len(rest) - len(vertices)
    assert cleaning.unused_vertices == 0 and cleaning.dropped_faces == 0
    assert (len(cleaned), len(cleaned_faces)) == (len(vertices), len(faces))
    validate_surface(cleaned, cleaned_faces, "seamed.obj")
    validate_surface(cleaned_target, cleaned_faces, "target.obj")
    np.testing.assert_allclose(cleaned_target, cleaned * np.array([1.0, 1.0, 1.3]))
    assert "welded" in cleaning.summary("seamed.obj") and f"{len(vertices)} vertices" in cleaning.summary("x")


def test_a_seam_that_a_target_opens_is_not_welded() -> None:
    vertices, faces = sphere_surface(0.02, 2)
    rest, split = _split_seam(vertices, faces)
    target = rest.copy()
    target[len(vertices):] += [0.0, 0.0, 0.001]  # the target tears the seam apart
    _, cleaned_faces, (cleaned_target,), cleaning = clean_design_surfaces(rest, split, [target])
    assert cleaning.welded_vertices == 0
    with pytest.raises(InputError, match="target.obj: not watertight"):
        validate_surface(cleaned_target, cleaned_faces, "target.obj")


def test_unused_vertices_and_repeated_faces_are_dropped() -> None:
    vertices, faces = sphere_surface(0.02, 2)
    extra = np.array([[0.5, 0.5, 0.5]])
    rest = np.vstack([extra, vertices])
    shifted = np.vstack([faces + 1, faces[:3] + 1])  # three faces exported twice
    cleaned, cleaned_faces, (target,), cleaning = clean_design_surfaces(rest, shifted, [rest * 1.1])
    assert (cleaning.unused_vertices, cleaning.dropped_faces, cleaning.welded_vertices) == (1, 3, 0)
    np.testing.assert_array_equal(cleaned, vertices)
    np.testing.assert_array_equal(cleaned_faces, faces)
    np.testing.assert_allclose(target, vertices * 1.1)


def test_a_clean_surface_passes_unchanged() -> None:
    vertices, faces = sphere_surface(0.02, 2)
    cleaned, cleaned_faces, _, cleaning = clean_design_surfaces(vertices, faces, [vertices])
    assert not cleaning.changed and cleaned is vertices and cleaned_faces is faces


def test_quads_are_triangulated_on_read(tmp_path) -> None:
    cube = tmp_path / "cube.obj"
    corners = [(x, y, z) for x in (0, 10) for y in (0, 10) for z in (0, 10)]
    quads = [(2, 4, 3, 1), (7, 8, 6, 5), (5, 6, 2, 1), (4, 8, 7, 3), (3, 7, 5, 1), (6, 8, 4, 2)]
    cube.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in corners)
                    + "".join("f " + " ".join(map(str, q)) + "\n" for q in quads))
    vertices, faces = read_surface(cube)
    assert faces.shape == (12, 3)
    validate_surface(vertices, faces, "cube.obj")


def test_sizes_that_say_the_units_are_wrong_are_refused() -> None:
    vertices, _ = sphere_surface(0.04, 1)
    check_design_scale(vertices, [vertices * 1.2], "rest.obj", ["bulge.obj"])
    with pytest.raises(InputError,
                       match=r"bulge.obj: the target is 1e\+03x the size of rest.obj; is it in other units"):
        check_design_scale(vertices, [vertices * 1000.0], "rest.obj", ["bulge.obj"])
    with pytest.raises(InputError, match=r"rest.obj: the surface is only 0.139 mm across \(is the file in metres\? "
                                         r"pass --units m\)"):
        check_design_scale(vertices * 1e-3, [vertices * 1e-3], "rest.obj", ["bulge.obj"])
    with pytest.raises(InputError, match=r"rest.obj: the surface is 139 m across, too large to print \(is the file in "
                                         r"millimetres\? pass --units mm\)"):
        check_design_scale(vertices * 1e3, [vertices * 1e3], "rest.obj", ["bulge.obj"], units="m")
