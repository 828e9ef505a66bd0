"""Generates the tracked robot's URDF and meshes in assets/urdf/.

The committed files are this script's output; tests/test_robot_urdf.py checks they still match, so
dimensions and inertias live in one place. Run: python scripts/make_robot_assets.py
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
import shapely.geometry as sg
import trimesh

OUT = Path(__file__).resolve().parent.parent / "assets" / "urdf"

# Overall envelope of the base (tracks included): 0.43 x 0.37 x 0.18 m, 35 kg in total.
LENGTH, WIDTH, HEIGHT, TOTAL_MASS = 0.43, 0.37, 0.18, 35.0
TRACK_W, TRACK_H, BELT_T = 0.075, 0.12, 0.01
TRACK_Y = WIDTH / 2 - TRACK_W / 2  # track centre line; gauge = 2 * TRACK_Y
SPROCKET_R = TRACK_H / 2
SPROCKET_X = LENGTH / 2 - SPROCKET_R
ROAD_R = 0.035
ROAD_XS = (-0.075, 0.0, 0.075)
HULL_L, HULL_W, HULL_Z0 = 0.38, WIDTH - 2 * TRACK_W, 0.03
HEAD_X = 0.12


def box_inertia(m: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    return m * (y * y + z * z) / 12, m * (x * x + z * z) / 12, m * (x * x + y * y) / 12


def cyl_inertia_y(m: float, r: float, h: float) -> tuple[float, float, float]:
    """Cylinder whose axis is y."""
    side = m * (3 * r * r + h * h) / 12
    return side, m * r * r / 2, side


def cyl_inertia_z(m: float, r: float, h: float) -> tuple[float, float, float]:
    side = m * (3 * r * r + h * h) / 12
    return side, side, m * r * r / 2


def fmt(*v: float) -> str:
    return " ".join(f"{x:.10g}" for x in v)


@dataclass
class Link:
    name: str
    mass: float = 0.0
    inertia: tuple[float, float, float] = (0.0, 0.0, 0.0)
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    visuals: tuple[str, ...] = ()
    collisions: tuple[str, ...] = ()

    def xml(self) -> str:
        parts = [f"  <link name={quoteattr(self.name)}>"]
        if self.mass > 0:
            ixx, iyy, izz = self.inertia
            parts.append(
                f'    <inertial><origin xyz="{fmt(*self.com)}" rpy="0 0 0"/><mass value="{self.mass:.6g}"/>'
                f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>'
            )
        parts += [f"    <visual>{v}</visual>" for v in self.visuals]
        parts += [f"    <collision>{c}</collision>" for c in self.collisions]
        parts.append("  </link>")
        return "\n".join(parts)


def geom(shape: str, xyz=(0, 0, 0), rpy=(0, 0, 0), material: str | None = None) -> str:
    mat = f'<material name="{material}"/>' if material else ""
    return f'<origin xyz="{fmt(*xyz)}" rpy="{fmt(*rpy)}"/><geometry>{shape}</geometry>{mat}'


def joint(name: str, kind: str, parent: str, child: str, xyz=(0, 0, 0), rpy=(0, 0, 0), axis=None, limit=None):
    s = f'  <joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
    s += f'<origin xyz="{fmt(*xyz)}" rpy="{fmt(*rpy)}"/>'
    if axis is not None:
        s += f'<axis xyz="{fmt(*axis)}"/>'
    if limit is not None:
        lo, hi, effort, vel = limit
        s += f'<limit lower="{lo:.6g}" upper="{hi:.6g}" effort="{effort:.6g}" velocity="{vel:.6g}"/>'
    return s + "</joint>"


def stadium(half_len: float, radius: float) -> sg.Polygon:
    return sg.LineString([(-half_len, 0), (half_len, 0)]).buffer(radius, quad_segs=12)


def track_belt_mesh() -> trimesh.Trimesh:
    """Rubber belt: a stadium ring in the x-z plane, extruded along y, with grousers."""
    ring = stadium(SPROCKET_X, SPROCKET_R).difference(stadium(SPROCKET_X, SPROCKET_R - BELT_T))
    belt = trimesh.creation.extrude_polygon(ring, TRACK_W)
    belt.apply_translation([0, 0, -TRACK_W / 2])
    belt.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
    parts = [belt]
    # Grousers along the straight runs (top and bottom), 3 cm apart.
    for x in np.arange(-SPROCKET_X, SPROCKET_X + 1e-9, 0.03):
        for z in (-SPROCKET_R - 0.003, SPROCKET_R + 0.003):
            g = trimesh.creation.box(extents=[0.008, TRACK_W, 0.006])
            g.apply_translation([x, 0, z])
            parts.append(g)
    mesh = trimesh.util.concatenate(parts)
    mesh.apply_translation([0, 0, SPROCKET_R])  # belt bottom on the ground plane of the track link
    return mesh


def sprocket_mesh(teeth: int = 12) -> trimesh.Trimesh:
    """Drive sprocket: toothed disc in the x-z plane, axis y."""
    r_root, r_tip = SPROCKET_R - BELT_T - 0.008, SPROCKET_R - BELT_T
    pts = []
    for i in range(teeth * 4):
        a = 2 * math.pi * i / (teeth * 4)
        r = r_tip if (i % 4) in (1, 2) else r_root
        pts.append((r * math.cos(a), r * math.sin(a)))
    disc = trimesh.creation.extrude_polygon(sg.Polygon(pts), TRACK_W * 0.8)
    disc.apply_translation([0, 0, -TRACK_W * 0.4])
    disc.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
    return disc


def build() -> dict[str, str | bytes]:
    """Returns {relative path: content} for the URDF and its meshes."""
    files: dict[str, str | bytes] = {
        "meshes/track_belt.obj": track_belt_mesh().export(file_type="obj"),
        "meshes/sprocket.obj": sprocket_mesh().export(file_type="obj"),
    }
    links: list[Link] = []
    joints: list[str] = []
    hull_h = HEIGHT - HULL_Z0
    hull_z = HULL_Z0 + hull_h / 2

    masses = {
        "track": 1.6, "sprocket": 0.5, "idler": 0.35, "road_wheel": 0.15,
        "pan": 0.25, "tilt": 0.15, "camera": 0.072, "lidar": 0.17,
    }
    per_side = masses["track"] + masses["sprocket"] + masses["idler"] + 3 * masses["road_wheel"]
    hull_mass = TOTAL_MASS - 2 * per_side - sum(masses[k] for k in ("pan", "tilt", "camera", "lidar"))

    links.append(Link(
        "base_link", hull_mass, box_inertia(hull_mass, HULL_L, HULL_W, hull_h), (0, 0, hull_z),
        visuals=(geom(f'<box size="{fmt(HULL_L, HULL_W, hull_h)}"/>', (0, 0, hull_z), material="hull"),
                 geom(f'<box size="{fmt(0.06, HULL_W * 0.9, 0.01)}"/>', (HULL_L / 2 - 0.03, 0, HEIGHT),
                      material="dark")),
        collisions=(geom(f'<box size="{fmt(HULL_L, HULL_W, hull_h)}"/>', (0, 0, hull_z)),),
    ))
    for side, sign in (("left", 1), ("right", -1)):
        y = sign * TRACK_Y
        track = f"{side}_track"
        links.append(Link(
            track, masses["track"], box_inertia(masses["track"], LENGTH, TRACK_W, TRACK_H), (0, 0, TRACK_H / 2),
            visuals=(geom('<mesh filename="meshes/track_belt.obj"/>', material="rubber"),),
            # Collision matches the track's footprint on the ground and its height.
            collisions=(geom(f'<box size="{fmt(LENGTH, TRACK_W, TRACK_H)}"/>', (0, 0, TRACK_H / 2)),),
        ))
        joints.append(joint(f"{track}_joint", "fixed", "base_link", track, (0, y, 0)))
        wheels = [(f"{side}_sprocket", -SPROCKET_X, SPROCKET_R, "sprocket", "drive"),
                  (f"{side}_idler", SPROCKET_X, SPROCKET_R, "idler", "idler")]
        wheels += [(f"{side}_road_wheel_{i + 1}", x, ROAD_R + BELT_T, "road_wheel", "road")
                   for i, x in enumerate(ROAD_XS)]
        for name, x, z, kind, _role in wheels:
            m = masses[kind]
            r = SPROCKET_R - BELT_T if kind in ("sprocket", "idler") else ROAD_R
            if kind == "sprocket":
                vis = geom('<mesh filename="meshes/sprocket.obj"/>', material="metal")
            else:
                vis = geom(f'<cylinder radius="{r:.6g}" length="{TRACK_W * 0.7:.6g}"/>',
                           rpy=(math.pi / 2, 0, 0), material="metal")
            links.append(Link(name, m, cyl_inertia_y(m, r, TRACK_W * 0.7), visuals=(vis,)))
            joints.append(joint(f"{name}_joint", "continuous", track, name, (x, 0, z), axis=(0, 1, 0),
                                limit=(0, 0, 20.0, 40.0)))

    # Pan/tilt head at the front of the hull; the camera looks along +x.
    links.append(Link(
        "pan_link", masses["pan"], cyl_inertia_z(masses["pan"], 0.03, 0.04), (0, 0, 0.02),
        visuals=(geom('<cylinder radius="0.03" length="0.04"/>', (0, 0, 0.02), material="dark"),),
    ))
    joints.append(joint("pan_joint", "revolute", "base_link", "pan_link", (HEAD_X, 0, HEIGHT), axis=(0, 0, 1),
                        limit=(-2.7, 2.7, 2.0, 3.0)))
    links.append(Link(
        "tilt_link", masses["tilt"], box_inertia(masses["tilt"], 0.04, 0.1, 0.05), (0, 0, 0),
        visuals=(geom(f'<box size="{fmt(0.03, 0.11, 0.01)}"/>', (0, 0, -0.02), material="dark"),
                 geom(f'<box size="{fmt(0.03, 0.01, 0.05)}"/>', (0, 0.05, 0), material="dark"),
                 geom(f'<box size="{fmt(0.03, 0.01, 0.05)}"/>', (0, -0.05, 0), material="dark")),
    ))
    # Positive tilt pitches the camera down (rotation about +y turns +x towards -z).
    joints.append(joint("tilt_joint", "revolute", "pan_link", "tilt_link", (0, 0, 0.065), axis=(0, 1, 0),
                        limit=(-0.6, 0.9, 1.0, 3.0)))
    # realsense2_camera frames: camera_link (x fwd, y left, z up) -> camera_depth_frame -> optical frame.
    cam_box = f'<box size="{fmt(0.025, 0.09, 0.025)}"/>'
    links.append(Link(
        "camera_link", masses["camera"], box_inertia(masses["camera"], 0.025, 0.09, 0.025),
        visuals=(geom(cam_box, material="camera"),
                 geom(f'<box size="{fmt(0.002, 0.07, 0.012)}"/>', (0.0125, 0, 0), material="glass")),
        collisions=(geom(cam_box),),
    ))
    joints.append(joint("camera_joint", "fixed", "tilt_link", "camera_link", (0.0, 0, 0.0)))
    links.append(Link("camera_depth_frame"))
    joints.append(joint("camera_depth_joint", "fixed", "camera_link", "camera_depth_frame"))
    links.append(Link("camera_depth_optical_frame"))
    joints.append(joint("camera_depth_optical_joint", "fixed", "camera_depth_frame", "camera_depth_optical_frame",
                        rpy=(-math.pi / 2, 0, -math.pi / 2)))
    links.append(Link(
        "lidar_link", masses["lidar"], cyl_inertia_z(masses["lidar"], 0.035, 0.05),
        visuals=(geom('<cylinder radius="0.035" length="0.05"/>', (0, 0, -0.025), material="dark"),),
        collisions=(geom('<cylinder radius="0.035" length="0.05"/>', (0, 0, -0.025)),),
    ))
    joints.append(joint("lidar_joint", "fixed", "base_link", "lidar_link", (-0.1, 0, HEIGHT + 0.05)))

    materials = {
        "hull": "0.85 0.55 0.1 1", "rubber": "0.08 0.08 0.08 1", "metal": "0.55 0.55 0.6 1",
        "dark": "0.2 0.2 0.22 1", "camera": "0.15 0.15 0.17 1", "glass": "0.05 0.05 0.3 1",
    }
    body = ['<?xml version="1.0"?>',
            "<!-- Generated by scripts/make_robot_assets.py; edit that script, not this file. -->",
            '<robot name="tracktwin_tracked_robot">']
    body += [f'  <material name="{k}"><color rgba="{v}"/></material>' for k, v in materials.items()]
    body += [link.xml() for link in links]
    body += joints
    body.append("</robot>")
    files["tracked_robot.urdf"] = "\n".join(body) + "\n"
    return files


def main() -> int:
    for rel, content in build().items():
        path = OUT / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        mode = "wb" if isinstance(content, bytes) else "w"
        with open(path, mode) as f:
            f.write(content)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
