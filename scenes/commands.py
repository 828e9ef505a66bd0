"""`twin scenes ...`: list the built-in scenes, show one (details and a top-down map PNG)."""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2

from scenes.catalog import builtin_names, resolve_scene
from scenes.spec import Box, Cylinder, Mesh
from scenes.topdown import MapView, draw_map


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scenes", help="list and inspect scene specs",
                       description="Built-in scenes ship with tracktwin; any SceneSpec YAML file works too.")
    ssub = p.add_subparsers(dest="scenes_command", required=True, metavar="{list,show}")
    ls = ssub.add_parser("list", help="list the built-in scenes", description="List the built-in scenes.")
    ls.set_defaults(func=cmd_list)
    show = ssub.add_parser("show", help="print a scene's details and write its top-down map PNG",
                           description="Print a scene's details and write a top-down map PNG.")
    show.add_argument("scene", help="built-in name (see `twin scenes list`) or a SceneSpec YAML file")
    show.add_argument("--out", type=Path, default=None,
                      help="PNG path for the map (default: ./<name>_map.png)")
    show.add_argument("--size", type=int, default=800, help="map size in pixels (default 800)")
    show.set_defaults(func=cmd_show)


def cmd_list(args: argparse.Namespace) -> int:
    names = builtin_names()
    width = max(len(n) for n in names)
    for name in names:
        print(f"{name:<{width}}  {resolve_scene(name).description}")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    spec = resolve_scene(args.scene)
    kinds = {"box": 0, "cylinder": 0, "mesh": 0}
    for o in spec.obstacles:
        kinds[{Box: "box", Cylinder: "cylinder", Mesh: "mesh"}[type(o)]] += 1
    s = spec.robot_start
    print(f"name:        {spec.name}")
    print(f"description: {spec.description}")
    print(f"schema:      {spec.schema}")
    print(f"floor:       {spec.floor.size[0]:g} x {spec.floor.size[1]:g} m")
    print(f"walls:       {len(spec.walls)}")
    print(f"obstacles:   {len(spec.obstacles)} ({', '.join(f'{v} {k}' for k, v in kinds.items() if v)})")
    print(f"robot start: x={s.x:g} m, y={s.y:g} m, yaw={s.yaw:g} rad")
    if spec.generator:
        print(f"generator:   {spec.generator} (seed {spec.seed})")
    img, _ = draw_map(spec, MapView.fit(spec, args.size))
    out = args.out or Path(f"{spec.name}_map.png")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp.png")
    cv2.imwrite(str(tmp), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    tmp.replace(out)
    print(f"map:         {out}")
    return 0
