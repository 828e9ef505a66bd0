"""`twin scenes ...`: list the built-in scenes, show one (details and a top-down map PNG)."""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
from tqdm import tqdm

from scenes.atomic import atomic_path
from scenes.catalog import builtin_names, resolve_scene
from scenes.generate import FAMILIES, GeneratorConfig, GeneratorError, generate_one
from scenes.spec import Box, Chair, Cylinder, Mesh, Table, save_spec
from scenes.topdown import MapView, contact_sheet, draw_map


def add_commands(sub: argparse._SubParsersAction) -> dict[str, argparse._SubParsersAction]:
    """`twin scenes ...`; returns the scenes group so packages above can add to it (the CLI passes it on)."""
    p = sub.add_parser("scenes", help="list, show, generate and scan scene specs",
                       description="Built-in scenes ship with tracktwin; any SceneSpec YAML file works too.")
    ssub = p.add_subparsers(dest="scenes_command", required=True, metavar="SCENES_COMMAND")
    ls = ssub.add_parser("list", help="list the built-in scenes", description="List the built-in scenes.")
    ls.set_defaults(func=cmd_list)
    show = ssub.add_parser("show", help="print a scene's details and write its top-down map PNG",
                           description="Print a scene's details and write a top-down map PNG.")
    show.add_argument("scene", help="built-in name (see `twin scenes list`) or a SceneSpec YAML file")
    show.add_argument("--out", type=Path, default=None,
                      help="PNG path for the map (default: out/scenes/<name>_map.png)")
    show.add_argument("--size", type=int, default=800, help="map size in pixels (default 800)")
    show.set_defaults(func=cmd_show)
    gen = ssub.add_parser(
        "generate", help="write N seeded, validated random scenes of a family, plus a contact sheet",
        description="Generate SceneSpec YAML files. Scene i depends only on (family, seed, i): the same "
                    "arguments give byte-identical files. Invalid draws are redrawn, never written.")
    family_help = "; ".join(f"{k}: {(f.__doc__ or '').strip().rstrip('.')}" for k, f in sorted(FAMILIES.items()))
    gen.add_argument("--family", required=True, choices=sorted(FAMILIES), help=family_help)
    gen.add_argument("--count", type=int, default=10, help="how many scenes (default 10)")
    gen.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    gen.add_argument("--out", type=Path, required=True, help="output folder")
    gen.add_argument("--ray-address", default="", metavar="ADDRESS",
                     help="shard over Ray: 'auto', 'ray://host:10001', or 'local' (same files as without)")
    gen.add_argument("--mesh", action="append", default=[], metavar="FILE",
                     help="a user mesh (OBJ, PLY, STL, GLB) the families may place; repeat for more")
    gen.add_argument("--persons-yield", action=argparse.BooleanOptionalAction, default=None,
                     help="persons make way for the robot, as people do, or (--no-persons-yield) keep to their "
                          "paths and walk into it (default: as the family has it; cafe's yield)")
    gen.set_defaults(func=cmd_generate)
    return {"scenes": ssub}


def cmd_list(args: argparse.Namespace) -> int:
    names = builtin_names()
    width = max(len(n) for n in names)
    for name in names:
        print(f"{name:<{width}}  {resolve_scene(name).description}")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    spec = resolve_scene(args.scene)
    kinds = {"box": 0, "cylinder": 0, "table": 0, "chair": 0, "mesh": 0}
    for o in spec.obstacles:
        kinds[{Box: "box", Cylinder: "cylinder", Table: "table", Chair: "chair", Mesh: "mesh"}[type(o)]] += 1
    s = spec.robot_start
    print(f"name:        {spec.name}")
    print(f"description: {spec.description}")
    print(f"schema:      {spec.schema}")
    print(f"floor:       {spec.floor.size[0]:g} x {spec.floor.size[1]:g} m")
    print(f"walls:       {len(spec.walls)}")
    print(f"obstacles:   {len(spec.obstacles)} ({', '.join(f'{v} {k}' for k, v in kinds.items() if v)})")
    print(f"persons:     {len(spec.persons)}")
    print(f"robot start: x={s.x:g} m, y={s.y:g} m, yaw={s.yaw:g} rad")
    if spec.generator:
        print(f"generator:   {spec.generator} (seed {spec.seed})")
    img, _ = draw_map(spec, MapView.fit(spec, args.size))
    out = args.out or Path("out/scenes") / f"{spec.name}_map.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_rgb_png(out, img)
    print(f"map:         {out}")
    return 0


def cmd_generate(args: argparse.Namespace) -> int:
    if args.count < 1:
        raise GeneratorError("--count must be >= 1")
    config = GeneratorConfig(meshes=tuple(args.mesh), persons_yield=args.persons_yield)
    config.check()
    args.out.mkdir(parents=True, exist_ok=True)
    if args.ray_address:
        from scenes.ray_generate import generate_sharded

        specs = generate_sharded(args.family, args.seed, args.count, config, args.ray_address)
    else:
        specs = [generate_one(args.family, args.seed, i, config)
                 for i in tqdm(range(args.count), desc=f"generate {args.family}", unit="scene")]
    for spec in specs:
        save_spec(spec, args.out / f"{spec.name}.yaml")
    sheet = args.out / "contact_sheet.png"
    write_rgb_png(sheet, contact_sheet(specs))
    print(f"wrote {len(specs)} scenes to {args.out} and {sheet}")
    return 0


def write_rgb_png(path: Path, rgb) -> None:
    """Atomic PNG write: a reader never sees half an image."""
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
            raise OSError(f"{path}: could not write PNG")
