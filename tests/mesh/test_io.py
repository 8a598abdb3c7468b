"""Surface and tet mesh IO: round trips in every format, units, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pneu_ros.errors import InputError
from pneu_ros.mesh import read_surface, read_tet_mesh, sphere_surface, tetrahedralize, write_surface, write_tet_mesh


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply", ".msh", ".vtu"])
def test_surface_round_trip_keeps_order_and_units(tmp_path: Path, suffix: str) -> None:
    vertices, faces = sphere_surface(0.01, 1)
    path = tmp_path / f"s{suffix}"
    write_surface(path, vertices, faces)  # millimetres in the file
    v, f = read_surface(path)
    if suffix == ".stl":
        # STL stores corners per triangle (float32): the weld gives first-appearance order.
        assert len(v) == len(vertices)
        np.testing.assert_allclose(v[f], vertices[faces], atol=1e-9)
    elif suffix == ".ply":  # float32 storage in trimesh's PLY writer
        np.testing.assert_allclose(v, vertices, atol=1e-9)
        assert np.array_equal(f, faces)
    else:
        np.testing.assert_allclose(v, vertices, rtol=1e-14, atol=1e-18)
        assert np.array_equal(f, faces)
    v_m, _ = read_surface(path, units="m")
    np.testing.assert_allclose(v_m, v * 1e3, rtol=1e-12)


def test_tet_mesh_round_trip(tmp_path: Path) -> None:
    vertices, faces = sphere_surface(0.01, 1)
    inner_v, inner_f = sphere_surface(0.004, 1)
    mesh = tetrahedralize(vertices, faces, regions=[(inner_v, inner_f, 3)])
    for suffix in (".vtu", ".msh"):
        path = tmp_path / f"m{suffix}"
        write_tet_mesh(path, mesh, cell_data={"E": np.full(mesh.n_tets, 2.0)})
        back = read_tet_mesh(path)
        np.testing.assert_allclose(back.vertices, mesh.vertices, rtol=1e-12, atol=1e-18)
        assert np.array_equal(back.tets, mesh.tets)
        assert np.array_equal(back.region, mesh.region)


def test_read_errors_are_one_line_input_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such file"):
        read_surface(tmp_path / "missing.obj")
    with pytest.raises(InputError, match="unsupported file type"):
        read_surface(tmp_path / "x.txt")
    garbage = tmp_path / "bad.vtu"
    garbage.write_text("this is not a mesh")
    with pytest.raises(InputError, match="cannot read"):
        read_surface(garbage)
    with pytest.raises(InputError, match="cannot read"):
        read_tet_mesh(garbage)
    with pytest.raises(InputError, match="--units"):
        read_surface(garbage, units="inch")
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\n")
    with pytest.raises(InputError, match=r"empty\.obj"):
        read_surface(empty)


def test_surface_file_has_no_tets(tmp_path: Path) -> None:
    vertices, faces = sphere_surface(0.01, 1)
    path = tmp_path / "s.vtu"
    write_surface(path, vertices, faces)
    with pytest.raises(InputError, match="no tetra cells"):
        read_tet_mesh(path)


def test_write_tet_mesh_checks_cell_data_length(tmp_path: Path) -> None:
    vertices, faces = sphere_surface(0.01, 1)
    mesh = tetrahedralize(vertices, faces)
    with pytest.raises(InputError, match="cell_data"):
        write_tet_mesh(tmp_path / "m.vtu", mesh, cell_data={"E": np.zeros(3)})
    assert not (tmp_path / "m.vtu").exists()


def test_a_binary_garbage_file_is_refused_in_one_line(tmp_path) -> None:
    garbage = tmp_path / "scan.obj"
    garbage.write_bytes(np.random.default_rng(0).integers(0, 256, 3000, dtype=np.uint8).tobytes())
    with pytest.raises(InputError) as raised:
        read_surface(garbage)
    message = str(raised.value)
    assert message.startswith(f"{garbage}: ") and "\n" not in message and "No module" not in message
