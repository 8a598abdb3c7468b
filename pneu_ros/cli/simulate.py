"""``pneu simulate``: inflate the chambers of a soft object and report its equilibrium.

Input is a closed surface (meshed with TetGen, optionally with ``--chamber`` surfaces as
holes) or a tet mesh (MSH/VTU; its inner boundary surfaces are the chambers). Lengths in
the files, ``--fix`` and ``--max-volume`` are in ``--units`` (mm by default); pressures are
gauge, in Pa; E in Pa; inside, everything is SI (m, Pa). Output (``-o``) is the deformed
tet mesh (VTU, with displacement) or the deformed outer surface (OBJ), written only when
the solve converged.

Exit status: 0 converged, 1 not converged, 2 bad input (one-line error, no output file).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import operator
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError

if TYPE_CHECKING:
    from ..mesh import TetMesh


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "simulate", help="equilibrium of a soft object under gauge chamber pressures (Neo-Hookean FEM)",
        description=(__doc__ or "").replace("``", ""), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mesh", metavar="SURFACE_OR_TETMESH",
                   help="closed surface (OBJ, STL, PLY, MSH, VTU) or tet mesh (MSH, VTU), in --units")
    p.add_argument("--chamber", action="append", default=[], metavar="INNER_SURFACE",
                   help="closed chamber surface inside the object, in --units (repeatable)")
    p.add_argument("--pressure", nargs="+", type=float, required=True, metavar="PA",
                   help="gauge pressure per chamber, Pa (relative to the atmosphere)")
    p.add_argument("--fix", metavar="EXPR",
                   help="vertices to hold fixed: a predicate on x, y, z in --units, e.g. 'z < 0.5'; "
                        "default: none fixed, rigid motions removed")
    p.add_argument("--E", type=float, default=5.0e5, dest="youngs_modulus", metavar="PA",
                   help="Young's modulus, Pa (default 5e5)")
    p.add_argument("--nu", type=float, default=None, dest="poisson_ratio", metavar="V",
                   help="Poisson's ratio in (-1, 0.5) (default: fem.poisson_ratio of design.yaml)")
    p.add_argument("--element", default=None,
                   choices=("nodal_pressure", "nodal_pressure_star", "linear", "quadratic_mean_dilatation",
                            "quadratic"),
                   help="tet element (default: fem.element of design.yaml, nodal_pressure; linear is the paper's; "
                        "the quadratic ones are the accurate reference, about 10x slower on the same mesh)")
    p.add_argument("--units", default="mm", choices=("mm", "m"), help="length unit of files and --fix (default mm)")
    p.add_argument("--max-volume", type=float, default=None, metavar="V",
                   help="TetGen maximum tet volume, in --units cubed (surface input only)")
    p.add_argument("-o", "--output", metavar="OUT.vtu|OUT.obj",
                   help="write the deformed tet mesh (.vtu) or deformed outer surface (.obj), in --units")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=run)


_COMPARE = {ast.Lt: operator.lt, ast.LtE: operator.le, ast.Gt: operator.gt, ast.GtE: operator.ge,
            ast.Eq: operator.eq, ast.NotEq: operator.ne}
_BINARY: dict[type[ast.operator], Callable[[Any, Any], Any]] = {
    ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv,
    ast.Pow: operator.pow, ast.Mod: operator.mod, ast.BitAnd: np.logical_and, ast.BitOr: np.logical_or}
_FUNCTIONS = {"abs": np.abs, "sqrt": np.sqrt}


def fix_mask(expression: str, vertices: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Evaluate a predicate on ``x, y, z`` (arrays, input units) safely: ``(n,) bool``.

    Allowed: numbers, x, y, z, + - * / ** %, comparisons (chained too), and/or/not, & |,
    abs() and sqrt().
    """
    try:
        tree = ast.parse(expression, mode="eval")
    except SyntaxError:
        raise InputError(f"--fix {expression!r}: not a valid expression") from None
    names = {"x": vertices[:, 0], "y": vertices[:, 1], "z": vertices[:, 2]}

    def evaluate(node: ast.AST) -> Any:  # a number, or an array or bool array over the vertices
        if isinstance(node, ast.Expression):
            return evaluate(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            return node.value
        if isinstance(node, ast.Name) and node.id in names:
            return names[node.id]
        if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
            return _BINARY[type(node.op)](evaluate(node.left), evaluate(node.right))
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return -evaluate(node.operand)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.UAdd):
            return evaluate(node.operand)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.Not, ast.Invert)):
            return np.logical_not(evaluate(node.operand))
        if isinstance(node, ast.BoolOp):
            values = [evaluate(v) for v in node.values]
            combine = np.logical_and if isinstance(node.op, ast.And) else np.logical_or
            out = values[0]
            for v in values[1:]:
                out = combine(out, v)
            return out
        if isinstance(node, ast.Compare) and all(type(op) in _COMPARE for op in node.ops):
            left = evaluate(node.left)
            out = None
            for op, comparator in zip(node.ops, node.comparators, strict=True):
                right = evaluate(comparator)
                part = _COMPARE[type(op)](left, right)
                out = part if out is None else np.logical_and(out, part)
                left = right
            return out
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in _FUNCTIONS
                and len(node.args) == 1 and not node.keywords):
            return _FUNCTIONS[node.func.id](evaluate(node.args[0]))
        raise InputError(f"--fix {expression!r}: {type(node).__name__} is not allowed "
                         "(use x, y, z, numbers, arithmetic, comparisons, and/or/not, abs, sqrt)")

    value = np.broadcast_to(np.asarray(evaluate(tree)), (len(vertices),))
    if value.dtype != bool:
        raise InputError(f"--fix {expression!r}: is not a predicate (use a comparison such as 'z < 0.5')")
    return np.array(value)


def _load(args: argparse.Namespace, scale: float) -> tuple[TetMesh, NDArray[np.int64], list[NDArray[np.int64]]]:
    """(TetMesh, outer faces, chamber faces list) from the input files."""
    from ..mesh import read_surface, read_tet_mesh, tetrahedralize, validate_domain
    from ..mesh.hygiene import check_design_scale

    path = Path(args.mesh)
    suffix = path.suffix.lower()
    is_tet_mesh = False
    if suffix in (".msh", ".vtu"):
        if not path.is_file():
            raise InputError(f"{path}: no such file")
        from ..mesh.io import _meshio_read

        is_tet_mesh = any(c.type == "tetra" for c in _meshio_read(path).cells)
    if is_tet_mesh:
        if args.max_volume is not None:
            raise InputError("--max-volume: only applies to a surface input, not a tet mesh")
        mesh = read_tet_mesh(path, args.units)
        check_design_scale(mesh.vertices, [], str(path), [], args.units)  # a units mistake, before any solve
        components = mesh.boundary_components()
        outer_faces = components[0]
        if args.chamber:
            chambers = [_match_chamber(mesh, read_surface(c, args.units), c) for c in args.chamber]
        else:
            chambers = components[1:]
        return mesh, outer_faces, chambers
    outer = read_surface(path, args.units)
    check_design_scale(outer[0], [], str(path), [], args.units)
    chamber_surfaces = [read_surface(c, args.units) for c in args.chamber]
    validate_domain(outer, chamber_surfaces, str(path), [str(c) for c in args.chamber])
    max_volume = None if args.max_volume is None else args.max_volume * scale**3
    mesh = tetrahedralize(outer[0], outer[1], holes=chamber_surfaces, max_volume=max_volume)
    offsets = np.cumsum([len(outer[0])] + [len(v) for v, _ in chamber_surfaces])
    chambers = [f + offsets[k] for k, (_, f) in enumerate(chamber_surfaces)]
    return mesh, outer[1], chambers


def _match_chamber(mesh: TetMesh, surface: tuple[NDArray[np.float64], NDArray[np.int64]],
                   name: str) -> NDArray[np.int64]:
    """Chamber triangles of a tet mesh located by the vertex positions of a chamber file."""
    from scipy.spatial import cKDTree

    vertices, faces = surface
    tree = cKDTree(mesh.vertices)
    distance, index = tree.query(vertices)
    tolerance = 1e-9 * float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    if np.any(distance > tolerance):
        raise InputError(f"{name}: {int(np.sum(distance > tolerance))} chamber vertices "
                         "are not vertices of the tet mesh")
    mapped = index[faces]
    boundary = {tuple(sorted(f)) for f in mesh.boundary_faces.tolist()}
    if not all(tuple(sorted(f)) in boundary for f in mapped.tolist()):
        raise InputError(f"{name}: the chamber triangles are not boundary faces of the tet mesh")
    return mapped


def _volume(x: NDArray[np.float64], faces: NDArray[np.int64]) -> float:
    from ..fem import chamber_volume

    return chamber_volume(x, faces)


def run(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    from ..atomic import check_creatable
    from ..config import design_config
    from ..fem import elastic_model, solve_equilibrium
    from ..mesh import TetMesh, write_surface, write_tet_mesh
    from ..units import length_scale

    scale = length_scale(args.units)
    params = design_config().fem
    if args.element is not None:
        params = dataclasses.replace(params, element=args.element)
    nu = params.poisson_ratio if args.poisson_ratio is None else args.poisson_ratio
    if not args.youngs_modulus > 0 or not np.isfinite(args.youngs_modulus):
        raise InputError(f"--E: must be > 0 Pa, got {args.youngs_modulus}")
    if not -1.0 < nu < 0.5:
        raise InputError(f"--nu: must lie in (-1, 0.5), got {nu}")
    if args.max_volume is not None and not 0 < args.max_volume < np.inf:
        raise InputError(f"--max-volume: must be a finite number > 0, got {args.max_volume}")
    if args.output is not None:
        if Path(args.output).suffix.lower() not in (".vtu", ".obj"):
            raise InputError(f"-o {args.output}: expected a .vtu or .obj file")
        check_creatable(args.output)
    pressures = np.asarray(args.pressure, dtype=np.float64)
    if not np.all(np.isfinite(pressures)):
        raise InputError("--pressure: values must be finite (Pa, gauge)")

    mesh, outer_faces, chambers = _load(args, scale)
    if len(chambers) == 0:
        raise InputError(f"{args.mesh}: the object has no chamber (give --chamber INNER_SURFACE)")
    if len(pressures) != len(chambers):
        raise InputError(f"--pressure: got {len(pressures)} values for {len(chambers)} chambers")
    fixed = None
    if args.fix:
        fixed = fix_mask(args.fix, mesh.vertices / scale)
        if fixed.all():
            raise InputError(f"--fix {args.fix!r}: selects every vertex; nothing left to move")

    model = elastic_model(mesh, args.youngs_modulus, nu, lame=params.lame, element=params.element)
    result = solve_equilibrium(model, chambers, pressures, fixed=fixed, params=params)
    rest = mesh.vertices
    report = {
        "converged": bool(result.converged),
        "newton_iterations": int(result.newton_iterations),
        "residual": float(result.residual),
        "n_vertices": mesh.n_vertices,
        "n_tets": mesh.n_tets,
        "element": params.element,
        "chamber_volume_rest": [_volume(rest, f) for f in chambers],
        "chamber_volume": [float(v) for v in result.chamber_volumes],
        "outer_volume_rest": _volume(rest, outer_faces),
        "outer_volume": _volume(result.x, outer_faces),
        "max_displacement": float(np.linalg.norm(result.x - rest, axis=1).max()),
    }
    if result.converged and args.output is not None:
        out = Path(args.output)
        if out.suffix.lower() == ".vtu":
            write_tet_mesh(out, TetMesh(result.x, mesh.tets, mesh.region), units=args.units,
                           point_data={"displacement": (result.x - rest) / scale})
        else:
            write_surface(out, result.x, outer_faces, units=args.units)
    report["seconds"] = time.perf_counter() - start
    if args.json:
        print(json.dumps(report))
    else:
        for key, value in report.items():
            print(f"{key:20s} {value}")
    if not result.converged:
        import sys

        print(f"pneu simulate: Newton did not converge (relative residual {result.residual:.3g})", file=sys.stderr)
        return 1
    return 0
