"""End to end on the synthetic design: files load back, volumes add up, channels open, Hausdorff."""

from __future__ import annotations

import json

import meshio
import numpy as np
import pytest
import trimesh
from fabricate_synthetic import synthetic_design

from pneu_ros.errors import InputError
from pneu_ros.fabricate import FabricateParams, FabricationInput, fabricate, write_fabrication
from pneu_ros.fabricate.export import read_3mf
from pneu_ros.mesh import signed_volume


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    design = synthetic_design()
    result = fabricate(design, FabricateParams(hausdorff_samples=4000))
    out = tmp_path_factory.mktemp("fab") / "fabrication"
    files = write_fabrication(out, result, design, dpi=60)
    return design, result, out, files


def test_every_listed_file_exists_and_parts_load_back_watertight(written):
    design, result, out, files = written
    assert all((out / f).is_file() and (out / f).stat().st_size > 0 for f in files)
    stls = sorted((out / "parts").glob("*.stl"))
    assert len(stls) == len(result.parts) >= 3
    for path in stls:
        part = trimesh.load(str(path))
        assert part.is_watertight and part.is_winding_consistent and part.volume > 0, path.name
    objects = read_3mf(out / "object.3mf")
    assert sorted(o["material"] for o in objects) == sorted(result.palette.materials[k].name for k in result.parts)
    for obj in objects:
        assert trimesh.Trimesh(obj["vertices"], obj["faces"]).is_watertight, obj["name"]
    for path in (out / "split").glob("piece_*/*.stl"):
        assert trimesh.load(str(path)).is_watertight, path
    assert len(list((out / "split").glob("piece_*.3mf"))) == len(result.pieces) >= 2
    vtu = meshio.read(out / "print_mesh.vtu")
    material = np.concatenate(vtu.cell_data["material"])
    channel = np.concatenate(vtu.cell_data["channel"])
    assert len(material) == design.mesh.n_tets and set(material) == set(result.parts)
    assert set(channel) == {-1} | {c.chamber for c in result.channels}


def _load_parts(out):
    """The printed parts as read back from their STL files: [(V mm, F)]."""
    parts = []
    for path in sorted((out / "parts").glob("*.stl")):
        mesh = trimesh.load(str(path))
        parts.append((np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)))
    return parts


def _inside(points_mm, vertices_mm, faces):
    import igl

    return igl.fast_winding_number(np.ascontiguousarray(vertices_mm), np.ascontiguousarray(faces, dtype=np.int64),
                                   np.ascontiguousarray(points_mm)) > 0.5


def _object_channel_volume(design, result, n=200_000):
    """Monte Carlo volume (m^3) of the object within each channel's radius of its centre line.

    Independent of the fabrication code's solids: uniform points in the channels' bounding box,
    kept when inside the outer surface, outside the chambers and within the radius of a centre
    line (test-local distances).
    """
    from pneu_ros.fabricate.channels import point_segment_distances

    v = design.mesh.vertices
    r = max(c.radius for c in result.channels)
    lines = np.vstack([c.centerline for c in result.channels])
    low, high = lines.min(axis=0) - r, lines.max(axis=0) + r
    points = np.random.default_rng(1).uniform(low, high, (n, 3))
    near = np.zeros(n, dtype=bool)
    for c in result.channels:
        near |= point_segment_distances(points, c.centerline) <= c.radius
    p = points[near] * 1e3

    def oriented(faces):
        return faces if signed_volume(v, faces) > 0 else faces[:, ::-1]

    keep = _inside(p, v * 1e3, oriented(design.outer_faces))
    for faces in design.chamber_faces:
        keep &= ~_inside(p, v * 1e3, oriented(faces))
    return float(np.prod(high - low)) * keep.sum() / n


def test_material_volume_is_object_minus_chambers_minus_channels(written):
    design, result, out, _ = written
    v = design.mesh.vertices
    # Independent of the tets: the outer surface's volume minus the chambers' (mm^3 -> m^3).
    solid = signed_volume(v, design.outer_faces) - sum(abs(signed_volume(v, f)) for f in design.chamber_faces)
    channels = _object_channel_volume(design, result)
    assert channels > 0.8 * np.pi * (2e-3) ** 2 * sum(c.length for c in result.channels)
    printed = sum(trimesh.Trimesh(v, f).volume for v, f in _load_parts(out)) * 1e-9
    assert abs(printed - (solid - channels)) <= 0.01 * (solid - channels)
    # The channels are under 1% of the object: check that they really are cut out, within the
    # Monte Carlo error (a few percent of the channel volume).
    assert abs((solid - printed) - channels) <= 0.1 * channels
    pieces = sum(trimesh.load(str(p)).volume for p in (out / "split").glob("piece_*/*.stl")) * 1e-9
    assert abs(pieces - printed) <= 1e-3 * printed


def _air_flood_fill(design, parts, plugs=(), spacing_mm=0.5):
    """Voxel flood fill of the air (6-connected) from inside each chamber: reaches the box's border?

    Voxel centres inside a part, or within a plug's radius of its polyline, are solid. Returns
    per chamber whether its air component touches the border of a box around the object.
    """
    from scipy import ndimage

    from pneu_ros.fabricate.channels import point_segment_distances

    v = design.mesh.vertices * 1e3
    low, high = v.min(axis=0) - 2 * spacing_mm, v.max(axis=0) + 2 * spacing_mm
    axes = [np.arange(a, b + spacing_mm, spacing_mm) for a, b in zip(low, high, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    points = grid.reshape(-1, 3)
    solid = np.zeros(len(points), dtype=bool)
    for pv, pf in parts:
        solid |= _inside(points, pv, pf)
    for line_mm, radius_mm in plugs:
        solid |= point_segment_distances(points, line_mm) <= radius_mm
    components, _ = ndimage.label(~solid.reshape(grid.shape[:3]))
    border = set(np.unique(np.concatenate([components[0].ravel(), components[-1].ravel(), components[:, 0].ravel(),
                                           components[:, -1].ravel(), components[:, :, 0].ravel(),
                                           components[:, :, -1].ravel()]))) - {0}
    flat = components.ravel()
    reached = []
    for faces in design.chamber_faces:
        chamber_points = v[np.unique(faces)]
        # A voxel deep inside the chamber: nearest to the chamber's centroid.
        seed = np.argmin(np.linalg.norm(points - chamber_points.mean(axis=0), axis=1))
        assert flat[seed] > 0, "the chamber's centre is not air"
        reached.append(int(flat[seed]) in border)
    return reached


def test_every_channel_connects_its_chamber_to_the_outside(written):
    design, result, out, _ = written
    parts = _load_parts(out)
    # Through the exported STL files, the air in every chamber reaches the outside...
    assert all(_air_flood_fill(design, parts))
    # ...and only through its channel: plugged (a slightly wider solid rod along each centre
    # line, stopping short of the chamber), every chamber is sealed.
    plugs = [(c.centerline[1:] * 1e3, c.radius * 1e3 + 0.75) for c in result.channels]
    assert not any(_air_flood_fill(design, parts, plugs))
    assert result.checks["channels_connect"]["pass"]


def test_quantized_hausdorff_is_reported_and_finite(written):
    design, result, out, _ = written
    summary = json.loads((out / "fabrication.json").read_text())
    quantized = summary["hausdorff"]["quantized"]
    continuous = summary["hausdorff"]["continuous"]
    assert len(quantized) == len(continuous) == len(design.targets)
    assert all(np.isfinite(q) for q in quantized)
    # The target is the continuous design's own simulation, so only quantization moves it.
    assert max(continuous) < 1e-9 < min(quantized) < 0.05
    report = (out / "report.md").read_text()
    assert "quantized design" in report and f"{quantized[0]:.3e}" in report
    # The synthetic soft tets are 1.00 MPa, the palette's soft base 1.01 MPa: the printed
    # design (palette moduli everywhere) is simulated apart and reported too.
    printed = summary["hausdorff"]["printed"]
    assert len(printed) == len(design.targets) and all(np.isfinite(p) for p in printed)
    assert printed != quantized and f"{printed[0]:.3e}" in report
    assert summary["all_checks_pass"], [k for k, v in summary["checks"].items() if not v["pass"]]


def test_split_plan_opens_every_chamber(written):
    design, result, _, _ = written
    opened = set()
    for plane in result.planes:
        opened |= set(plane.opens_chambers)
        assert 0.0 <= plane.score <= 1.0 and plane.chamber_area > 0
    assert opened == set(range(len(design.chamber_faces)))


def test_fabrication_input_refuses_mismatched_arrays():
    design = synthetic_design(with_targets=False)
    with pytest.raises(InputError, match="youngs_modulus: len"):
        FabricationInput(mesh=design.mesh, youngs_modulus=design.youngs_modulus[:-1], tet_kind=design.tet_kind,
                         tet_group=design.tet_group, chamber_faces=design.chamber_faces, outer_faces=design.outer_faces)
    with pytest.raises(InputError, match=r"pressures\[0\]: expected 1 values"):
        FabricationInput(mesh=design.mesh, youngs_modulus=design.youngs_modulus, tet_kind=design.tet_kind,
                         tet_group=design.tet_group, chamber_faces=design.chamber_faces,
                         outer_faces=design.outer_faces, pressures=(np.zeros(2),),
                         targets=(design.mesh.vertices,))
    with pytest.raises(InputError, match="no chambers"):
        FabricationInput(mesh=design.mesh, youngs_modulus=design.youngs_modulus, tet_kind=design.tet_kind,
                         tet_group=design.tet_group, chamber_faces=(), outer_faces=design.outer_faces)


def test_materials_do_not_overlap(written):
    from pneu_ros.mesh import winding_number

    design, result, _, _ = written
    rng = np.random.default_rng(0)
    centroids = design.mesh.vertices[design.mesh.tets].mean(axis=1)
    crossed = np.zeros(design.mesh.n_tets, dtype=bool)
    for channel in result.channels:
        crossed[channel.tets] = True  # tets the channel cuts into: their centroids may be air
    for material, _surface in result.parts.items():
        inside = np.flatnonzero((result.label == material) & ~crossed)
        sample = centroids[rng.choice(inside, size=min(150, len(inside)), replace=False)]
        for other, other_surface in result.parts.items():
            w = winding_number(sample, other_surface.vertices, other_surface.faces)
            expected = 1.0 if other == material else 0.0
            assert np.allclose(w, expected, atol=1e-6), (material, other)
    # Exactly (manifold3d's Boolean intersection, mm): parts share volume only where a split
    # vertex at a saddle moved its 2 um step into a neighbour, a film of nanometres on average.
    from pneu_ros.fabricate.csg import to_manifold

    solids = {k: to_manifold(s.vertices, s.faces, str(k)) for k, s in result.parts.items()}
    area = sum(solid.surface_area() for solid in solids.values())
    overlap = sum((solids[a] ^ solids[b]).volume() for a in solids for b in solids if a < b)
    assert overlap / area <= 0.01 * 2e-3  # mean depth <= 20 nm (mm^3 / mm^2 = mm)
    check = result.checks["material_overlap"]
    assert check["pass"] and abs(check["overlap_m3"] - overlap * 1e-9) <= 1e-3 * overlap * 1e-9 + 1e-21
