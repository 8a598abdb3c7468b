"""The working surface: kept when fine, remeshed when too fine or too uneven, targets mapped."""

from __future__ import annotations

import numpy as np
import pytest
from user_corpus import figure, skinny_bar

from pneu_ros.errors import InputError
from pneu_ros.mesh import sphere_surface, validate_surface
from pneu_ros.mesh.hygiene import clean_design_surfaces
from pneu_ros.mesh.remesh import WorkingSurfaceParams, triangle_aspect_ratios, working_surface


def test_a_fine_even_surface_is_kept_as_it_is() -> None:
    vertices, faces = sphere_surface(0.02, 3)
    working = working_surface(vertices, faces, [vertices * 1.1])
    assert not working.remeshed and working.vertices is vertices and working.deviation == 0.0
    assert "as it is" in working.summary(len(vertices))


def test_too_many_vertices_are_remeshed_and_targets_follow() -> None:
    shape = figure(2.0)
    rest, faces, (bulge,), _ = clean_design_surfaces(1e-3 * shape.rest, shape.faces, [1e-3 * shape.targets[0]])
    shift = np.array([0.003, -0.001, 0.002])
    working = working_surface(rest, faces, [bulge, rest + shift], WorkingSurfaceParams(max_vertices=2000))
    assert working.remeshed and "max_vertices" in working.reason
    assert 1500 <= len(working.vertices) <= 3200  # about the budget: checksurfdist keeps some vertices
    validate_surface(working.vertices, working.faces, "working rest")
    validate_surface(working.targets[0], working.faces, "working bulge")
    # Barycentric mapping carries an affine motion exactly.
    np.testing.assert_allclose(working.targets[1], working.vertices + shift, atol=1e-12)
    # The bulge's largest motion (4 mm) survives the remesh.
    motion = np.linalg.norm(working.targets[0] - working.vertices, axis=1).max()
    assert 3.5e-3 < motion <= 4.0e-3 + 1e-9
    assert 0 < working.deviation < 1e-3
    assert "mm from the input" in working.summary(len(rest))


def test_uneven_triangles_are_remeshed_at_their_own_size() -> None:
    shape = skinny_bar()
    rest = 1e-3 * shape.rest
    assert np.mean(triangle_aspect_ratios(rest, shape.faces) > 5) > 0.5
    working = working_surface(rest, shape.faces, [1e-3 * shape.targets[0]], WorkingSurfaceParams(max_aspect_ratio=5))
    assert working.remeshed and "aspect ratio" in working.reason
    assert np.mean(triangle_aspect_ratios(working.vertices, working.faces) > 5) < 0.05  # was 98 %
    validate_surface(working.targets[0], working.faces, "working bend")
    # A box: flat faces and sharp edges are kept.
    assert working.deviation < 1e-5


def test_bad_parameters_name_the_key() -> None:
    with pytest.raises(InputError, match="surface.max_deviation: must be > 0"):
        WorkingSurfaceParams(max_deviation=0.0)
    with pytest.raises(InputError, match="surface.edge_length"):
        WorkingSurfaceParams(edge_length=-1.0)


def test_config_section_equals_dataclass_defaults() -> None:
    import dataclasses

    from pneu_ros.config import build_params, load_design_config

    section = load_design_config()["surface"]
    assert build_params(WorkingSurfaceParams, section, "surface") == WorkingSurfaceParams()
    assert set(section) == {f.name for f in dataclasses.fields(WorkingSurfaceParams)}
