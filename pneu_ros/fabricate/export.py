"""Print files: STL per material, one 3MF with the materials assigned, and checks on them.

3MF is written directly (a zip of three XML parts, 3MF core specification 1.x): one
``<basematerials>`` group with a ``<base>`` per palette material, and one mesh object per
material whose ``pid``/``pindex`` point at it, so a slicer assigns the material per object.
Coordinates are in millimetres (``unit="millimeter"``).
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Sequence
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np
from numpy.typing import NDArray

from ..atomic import atomic_path
from ..units import length_scale

_CONTENT_TYPES = """<?xml version="1.0" encoding="UTF-8"?>
<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">
<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>
<Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>
</Types>
"""
_RELS = """<?xml version="1.0" encoding="UTF-8"?>
<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">
<Relationship Target="/3D/3dmodel.model" Id="rel0" Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/>
</Relationships>
"""
CORE_NAMESPACE = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"


def _hex_color(rgb: Sequence[float]) -> str:
    return "#" + "".join(f"{int(round(255 * float(c))):02X}" for c in rgb) + "FF"


def write_stl(path: str | os.PathLike[str], vertices: NDArray[np.float64], faces: NDArray[np.int64],
              units: str = "mm") -> None:
    """Binary STL of a surface (``vertices`` m), atomically, in ``units``."""
    import trimesh

    mesh = trimesh.Trimesh(np.asarray(vertices) / length_scale(units), np.asarray(faces), process=False)
    with atomic_path(path) as tmp:
        mesh.export(str(tmp), file_type="stl")


def write_3mf(path: str | os.PathLike[str], parts: Sequence[tuple[str, NDArray[np.float64], NDArray[np.int64]]],
              materials: Sequence[tuple[str, Sequence[float]]], part_material: Sequence[int]) -> None:
    """A 3MF package with one object per part and its material assigned.

    Args:
        path: output ``.3mf``.
        parts: ``(name, vertices (n, 3) m, faces (f, 3))`` per object.
        materials: ``(name, rgb)`` of each base material in the package, in ``pindex`` order.
        part_material: per part, the index into ``materials``.
    """
    scale = length_scale("mm")
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<model unit="millimeter" xml:lang="en-US" xmlns="{CORE_NAMESPACE}">',
             '<metadata name="Application">pneu_ros</metadata>',
             "<resources>", '<basematerials id="1">']
    lines += [f'<base name="{escape(name)}" displaycolor="{_hex_color(rgb)}"/>' for name, rgb in materials]
    lines.append("</basematerials>")
    for k, ((name, vertices, faces), material) in enumerate(zip(parts, part_material, strict=True)):
        v = np.asarray(vertices, dtype=np.float64) / scale
        f = np.asarray(faces, dtype=np.int64)
        lines.append(f'<object id="{k + 2}" name="{escape(name)}" type="model" pid="1" pindex="{int(material)}">')
        lines.append("<mesh><vertices>")
        lines.extend(f'<vertex x="{x:.6f}" y="{y:.6f}" z="{z:.6f}"/>' for x, y, z in v.tolist())
        lines.append("</vertices><triangles>")
        lines.extend(f'<triangle v1="{a}" v2="{b}" v3="{c}"/>' for a, b, c in f.tolist())
        lines.append("</triangles></mesh></object>")
    lines.append("</resources><build>")
    lines += [f'<item objectid="{k + 2}"/>' for k in range(len(parts))]
    lines.append("</build></model>")
    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as package:
            package.writestr("[Content_Types].xml", _CONTENT_TYPES)
            package.writestr("_rels/.rels", _RELS)
            package.writestr("3D/3dmodel.model", "\n".join(lines) + "\n")


def read_3mf(path: str | os.PathLike[str]) -> list[dict[str, object]]:
    """Read back what :func:`write_3mf` writes: per object its name, material name, V (mm), F."""
    import xml.etree.ElementTree as ElementTree

    ns = {"m": CORE_NAMESPACE}
    with zipfile.ZipFile(Path(path)) as package:
        root = ElementTree.fromstring(package.read("3D/3dmodel.model"))
    bases = [b.get("name") for b in root.findall("m:resources/m:basematerials/m:base", ns)]
    objects: list[dict[str, object]] = []
    for obj in root.findall("m:resources/m:object", ns):
        vertices = np.array([[float(v.attrib[a]) for a in "xyz"]
                             for v in obj.findall("m:mesh/m:vertices/m:vertex", ns)])
        faces = np.array([[int(t.attrib[a]) for a in ("v1", "v2", "v3")]
                          for t in obj.findall("m:mesh/m:triangles/m:triangle", ns)], dtype=np.int64)
        objects.append({"name": obj.get("name"), "material": bases[int(obj.attrib["pindex"])],
                        "vertices": vertices, "faces": faces})
    return objects


def surface_is_watertight(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> bool:
    """trimesh's check: every edge in exactly two faces, consistently wound, positive volume."""
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    return bool(mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0)


def surface_self_intersects(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> bool:
    """True if triangles of the surface intersect each other (TetGen's exact ``-d`` test)."""
    from ..errors import InputError
    from ..mesh import check_no_self_intersection

    try:
        check_no_self_intersection(vertices, faces, "part")
    except InputError as exc:
        if "intersects itself" in str(exc):
            return True
        raise
    return False
