"""``pneu scene``: write a test scene of the paper (rest.obj and target_*.obj, in mm).

Also writes ``scene.json``: the scene's name, targets, counts and the TetGen volume bound
(m^3) that gives the rest tet mesh Table 1's #tet (pass it on as
``--set chambers.max_tet_volume=V``; 0 means quality meshing alone does).
"""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "scene", help="write a built-in test scene (rest.obj, target_<name>.obj) in millimetres")
    p.add_argument("name", nargs="?", help="scene name (see --list)")
    p.add_argument("-o", "--output", help="output directory")
    p.add_argument("--list", action="store_true", help="print the scene names and exit")
    p.add_argument("--coarse", action="store_true",
                   help="about 1/5 of the paper's boundary vertex count, for fast tests")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json

    from ..atomic import atomic_directory, check_creatable
    from ..design.scenes import PAPER_CHAMBERS, SCENE_NAMES, make_scene, write_scene_surfaces
    from ..errors import InputError

    if args.list:
        for name in SCENE_NAMES:
            print(f"{name:18s} chambers expected: {PAPER_CHAMBERS[name] or 'refused (pure twist)'}")
        return 0
    if not args.name:
        raise InputError("scene: give a scene NAME or --list")
    if not args.output:
        raise InputError("scene: -o/--output DIR is required")
    check_creatable(args.output)
    scene = make_scene(args.name, coarse=args.coarse)
    max_volume = float(scene.max_tet_volume or 0.0)
    info = {"name": scene.name, "coarse": bool(args.coarse), "target_names": list(scene.target_names),
            "n_vertices": int(len(scene.rest_vertices)), "n_faces": int(len(scene.faces)),
            "max_tet_volume_m3": max_volume, "expected_chambers": PAPER_CHAMBERS[scene.name], "units": "mm"}
    with atomic_directory(args.output) as staging:
        write_scene_surfaces(scene, staging)
        (staging / "scene.json").write_text(json.dumps(info, indent=2) + "\n")
    print(f"{args.output}: rest.obj + {len(scene.targets)} target(s) "
          f"({', '.join(scene.target_names)}), {len(scene.rest_vertices)} vertices, mm")
    if max_volume > 0:
        print(f"for Table 1's tet count: pneu chambers ... --set chambers.max_tet_volume={max_volume:.3e}")
    return 0
