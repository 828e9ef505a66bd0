"""SceneSpec: the typed, versioned description of a world, and its YAML form.

World frame: x forward, y left, z up (REP 103), floor at z = 0, lengths in metres, angles in radians.
Loading never raises a bare KeyError or TypeError: every problem becomes a SceneSpecError that names
the file and the field path, e.g. ``office.yaml: obstacles[3].size: expected 3 numbers > 0``.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Union

import yaml

from scenes.atomic import write_text_atomic

SCHEMA = "tracktwin/scene@1"

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]
RGB = tuple[float, float, float]


class SceneSpecError(ValueError):
    """A scene file or dict that does not describe a valid scene."""

    def __init__(self, source: str, path: str, message: str):
        self.source, self.path, self.message = source, path, message
        where = f"{source}: {path}" if path else source
        super().__init__(f"{where}: {message}")


@dataclass(frozen=True)
class Pose2D:
    """A planar pose on the floor."""

    x: float = 0.0
    """Position along world x (m)."""
    y: float = 0.0
    """Position along world y (m)."""
    yaw: float = 0.0
    """Heading about world z (rad), 0 = facing +x."""


@dataclass(frozen=True)
class Wall:
    """A straight wall segment standing on the floor."""

    start: Vec2
    """One end of the wall's centre line (m)."""
    end: Vec2
    """The other end of the centre line (m)."""
    thickness: float = 0.1
    """Wall thickness (m)."""
    height: float = 1.0
    """Wall height (m)."""
    color: RGB = (0.8, 0.8, 0.78)
    """Base colour, linear RGB in [0, 1]."""

    def validate(self, err) -> None:
        """Raises SceneSpecError naming the field if the wall is unusable."""
        _positive(err, "thickness", self.thickness)
        _positive(err, "height", self.height)
        if math.dist(self.start, self.end) < 1e-6:
            err("end", "wall has zero length (start == end)")


@dataclass(frozen=True)
class Box:
    """An upright box obstacle."""

    center: Vec2
    """Centre of the footprint on the floor (m)."""
    size: Vec3
    """Extents along its own x, y and z (m)."""
    shape: Literal["box"] = "box"
    """Discriminator."""
    yaw: float = 0.0
    """Rotation about z (rad)."""
    color: RGB = (0.6, 0.45, 0.3)
    """Base colour, linear RGB in [0, 1]."""

    def validate(self, err) -> None:
        """Raises SceneSpecError naming the field if the box is unusable."""
        for i, s in enumerate(self.size):
            _positive(err, f"size[{i}]", s)


@dataclass(frozen=True)
class Cylinder:
    """An upright cylinder obstacle (a pillar, a bin, a table leg)."""

    center: Vec2
    """Centre of the footprint (m)."""
    radius: float
    """Radius (m)."""
    height: float
    """Height (m)."""
    shape: Literal["cylinder"] = "cylinder"
    """Discriminator."""
    color: RGB = (0.4, 0.5, 0.6)
    """Base colour, linear RGB in [0, 1]."""

    def validate(self, err) -> None:
        """Raises SceneSpecError naming the field if the cylinder is unusable."""
        _positive(err, "radius", self.radius)
        _positive(err, "height", self.height)


@dataclass(frozen=True)
class Mesh:
    """A user mesh (OBJ, PLY, STL, GLB), placed with its lowest point on the floor (or at `z`)."""

    path: str
    """Mesh file, relative to the scene file's folder or absolute."""
    center: Vec2
    """Where the mesh's x-y origin goes (m)."""
    shape: Literal["mesh"] = "mesh"
    """Discriminator."""
    yaw: float = 0.0
    """Rotation about z (rad)."""
    scale: float = 1.0
    """Uniform scale applied to the file's coordinates."""
    color: RGB = (0.5, 0.5, 0.5)
    """Base colour, linear RGB in [0, 1]."""
    z: float | None = None
    """Height of the file's z = 0 above the floor (m), for meshes whose heights are right as they are (a scan
    with its floor fitted to 0); None: the mesh's lowest point sits on the floor."""

    def validate(self, err) -> None:
        """Raises SceneSpecError naming the field if the mesh entry is unusable."""
        _positive(err, "scale", self.scale)
        if Path(self.path).suffix.lower() not in MESH_SUFFIXES:
            err("path", f"unsupported mesh type {Path(self.path).suffix!r}; use one of {sorted(MESH_SUFFIXES)}")


@dataclass(frozen=True)
class Table:
    """A table: a top on four legs. The robot fits under a typical top, so only the legs block it."""

    center: Vec2
    """Centre of the footprint (m)."""
    size: Vec3
    """Top length along its x, width along its y, and the table's height (m)."""
    shape: Literal["table"] = "table"
    """Discriminator."""
    yaw: float = 0.0
    """Rotation about z (rad)."""
    top_thickness: float = 0.04
    """Thickness of the top (m)."""
    leg_radius: float = 0.025
    """Radius of the legs (m), set in 5 cm from the corners."""
    color: RGB = (0.55, 0.38, 0.22)
    """Base colour, linear RGB in [0, 1]."""

    def validate(self, err) -> None:
        """Raises SceneSpecError naming the field if the table is unusable."""
        for i, v in enumerate(self.size):
            _positive(err, f"size[{i}]", v)
        _positive(err, "top_thickness", self.top_thickness)
        _positive(err, "leg_radius", self.leg_radius)
        if self.top_thickness >= self.size[2]:
            err("top_thickness", "must be less than the table's height")
        if 2 * (self.leg_radius + 0.05) >= min(self.size[0], self.size[1]):
            err("leg_radius", "legs do not fit under the top")


@dataclass(frozen=True)
class Chair:
    """A chair: a seat on four legs with a backrest along its -x edge; it faces +x."""

    center: Vec2
    """Centre of the seat (m)."""
    shape: Literal["chair"] = "chair"
    """Discriminator."""
    yaw: float = 0.0
    """Rotation about z (rad); the chair faces its +x."""
    seat: Vec2 = (0.42, 0.42)
    """Seat depth and width (m)."""
    seat_height: float = 0.45
    """Height of the seat's top (m)."""
    back_height: float = 0.9
    """Height of the backrest's top (m)."""
    leg_radius: float = 0.015
    """Radius of the legs (m)."""
    color: RGB = (0.25, 0.35, 0.6)
    """Base colour, linear RGB in [0, 1]."""

    def validate(self, err) -> None:
        """Raises SceneSpecError naming the field if the chair is unusable."""
        _positive(err, "seat[0]", self.seat[0])
        _positive(err, "seat[1]", self.seat[1])
        _positive(err, "seat_height", self.seat_height)
        _positive(err, "leg_radius", self.leg_radius)
        if self.back_height <= self.seat_height:
            err("back_height", "must be above seat_height")


MESH_SUFFIXES = {".obj", ".ply", ".stl", ".glb", ".gltf"}
Obstacle = Union[Box, Cylinder, Mesh, Table, Chair]  # noqa: UP007 (the parser dispatches on the Union's members)


@dataclass(frozen=True)
class Person:
    """A walking person: waypoints walked in order (looping), or a random walk from `start`."""

    start: Vec2
    """Where the person stands at the start of an episode (m)."""
    motion: Literal["waypoints", "random_walk"] = "waypoints"
    """How the person moves."""
    waypoints: tuple[Vec2, ...] = ()
    """Path for 'waypoints' motion, walked from `start`; it loops back to `start` if `loop`."""
    loop: bool = True
    """Walk the waypoints over and over (True) or stop at the last one."""
    speed: float = 1.0
    """Nominal walking speed (m/s); randomisation draws the actual speed per episode."""
    height: float = 1.7
    """Body height (m)."""
    color: RGB = (0.75, 0.55, 0.45)
    """Base colour of clothes and skin, linear RGB in [0, 1]."""
    yields: bool = False
    """The person makes way for the robot as people do: a step that would bring it nearer to the robot than
    a little personal space waits (waypoints) or turns away (random walk). Off, the person keeps to its path
    whatever the robot does, and walks into it (the worst case)."""

    def validate(self, err) -> None:
        """Raises SceneSpecError naming the field if the person is unusable."""
        _positive(err, "speed", self.speed)
        if not 1.0 <= self.height <= 2.2:
            err("height", f"must be between 1.0 and 2.2 m, got {self.height}")
        if self.motion == "waypoints" and not self.waypoints:
            err("waypoints", "'waypoints' motion needs at least one waypoint")


@dataclass(frozen=True)
class Floor:
    """The floor plane's extent and look; the robot drives on it."""

    size: Vec2 = (10.0, 10.0)
    """Extent along x and y (m), centred on the origin."""
    color: RGB = (0.55, 0.55, 0.55)
    """Base colour, linear RGB in [0, 1]."""

    def validate(self, err) -> None:
        """Raises SceneSpecError naming the field if the floor is unusable."""
        _positive(err, "size[0]", self.size[0])
        _positive(err, "size[1]", self.size[1])


@dataclass(frozen=True)
class SceneSpec:
    """A whole scene: floor, walls, obstacles and where the robot starts."""

    name: str
    """Short identifier, used in file names and logs."""
    schema: str = SCHEMA
    """Format version; loading refuses an unknown one."""
    description: str = ""
    """One line for people."""
    floor: Floor = field(default_factory=Floor)
    """The floor."""
    walls: tuple[Wall, ...] = ()
    """Wall segments."""
    obstacles: tuple[Obstacle, ...] = ()
    """Boxes, cylinders and meshes."""
    persons: tuple[Person, ...] = ()
    """Walking persons, moved every control step."""
    robot_start: Pose2D = field(default_factory=Pose2D)
    """The robot's base_link pose at the start of an episode."""
    generator: str = ""
    """Which generator and version wrote the file ('' for hand-written)."""
    seed: int | None = None
    """The generator's seed, if generated."""
    source_dir: str = field(default="", compare=False, metadata={"yaml": False})
    """Folder the spec was loaded from; relative mesh paths resolve against it. Not serialised."""

    def validate(self, err) -> None:
        """Checks every part of the spec; SceneSpecError names the first bad field."""
        if self.schema != SCHEMA:
            err("schema", f"unsupported schema {self.schema!r}; this tracktwin reads {SCHEMA!r}")
        if not self.name.strip():
            err("name", "must not be empty")

    def resolve(self, mesh: Mesh) -> Path:
        """A mesh entry's file, relative paths taken from the spec file's folder."""
        p = Path(mesh.path)
        return p if p.is_absolute() else Path(self.source_dir or ".") / p


def _positive(err, name: str, value: float) -> None:
    if not (value > 0 and math.isfinite(value)):
        err(name, f"must be a finite number > 0, got {value!r}")


# --- parsing ---------------------------------------------------------------------------------


def _parse(tp: Any, value: Any, path: str, fail) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (Union, types.UnionType):
        if type(None) in args and value is None:
            return None
        members = [a for a in args if a is not type(None)]
        if len(members) == 1:
            return _parse(members[0], value, path, fail)
        return _parse_tagged(members, value, path, fail)
    if origin is Literal:
        if value not in args:
            fail(path, f"expected one of {list(args)}, got {value!r}")
        return value
    if dataclasses.is_dataclass(tp):
        return _parse_dataclass(tp, value, path, fail)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            fail(path, f"expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_parse(args[0], v, f"{path}[{i}]", fail) for i, v in enumerate(value))
        if len(value) != len(args):
            fail(path, f"expected {len(args)} values, got {len(value)}: {value!r}")
        return tuple(_parse(a, v, f"{path}[{i}]", fail) for i, (a, v) in enumerate(zip(args, value, strict=True)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail(path, f"expected a number, got {value!r}")
        if not math.isfinite(value):
            fail(path, f"expected a finite number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            fail(path, f"expected an integer, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            fail(path, f"expected a string, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            fail(path, f"expected true or false, got {value!r}")
        return value
    raise TypeError(f"spec parser does not handle {tp!r}")  # a bug in the schema, not in the input


def _parse_tagged(members: list[Any], value: Any, path: str, fail) -> Any:
    tags = {typing.get_args(typing.get_type_hints(m)["shape"])[0]: m for m in members}
    if not isinstance(value, dict):
        fail(path, f"expected a mapping with 'shape', got {value!r}")
    tag = value.get("shape")
    if tag not in tags:
        fail(f"{path}.shape", f"expected one of {sorted(tags)}, got {tag!r}")
    return _parse_dataclass(tags[tag], value, path, fail)


def _parse_dataclass(cls: Any, value: Any, path: str, fail) -> Any:
    if not isinstance(value, dict):
        fail(path or cls.__name__, f"expected a mapping for {cls.__name__}, got {value!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.metadata.get("yaml", True)}
    prefix = f"{path}." if path else ""
    unknown = sorted(set(value) - set(fields))
    if unknown:
        fail(f"{prefix}{unknown[0]}", f"unknown field for {cls.__name__}; known: {sorted(fields)}")
    kwargs = {}
    for name, f in fields.items():
        if name in value:
            kwargs[name] = _parse(hints[name], value[name], f"{prefix}{name}", fail)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            fail(f"{prefix}{name}", "required field is missing")
    obj = cls(**kwargs)
    if hasattr(obj, "validate"):
        obj.validate(lambda field_name, msg: fail(f"{prefix}{field_name}", msg))
    return obj


def spec_from_dict(data: Any, source: str = "<dict>", source_dir: str = "") -> SceneSpec:
    """Builds a validated SceneSpec; raises SceneSpecError naming `source` and the field path."""

    def fail(path: str, message: str) -> typing.NoReturn:
        raise SceneSpecError(source, path, message)

    spec = _parse_dataclass(SceneSpec, data, "", fail)
    return dataclasses.replace(spec, source_dir=source_dir)


def load_spec(path: str | Path) -> SceneSpec:
    """Reads a SceneSpec YAML file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise SceneSpecError(str(path), "", f"cannot read: {e.strerror or e}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        raise SceneSpecError(str(path), "", f"invalid YAML: {where}{getattr(e, 'problem', e)}") from None
    return spec_from_dict(data, str(path), str(path.parent))


def spec_to_dict(spec: SceneSpec) -> dict[str, Any]:
    """The YAML form: plain dicts, lists and numbers, with defaults written out."""

    def conv(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v) if f.metadata.get("yaml", True)}
        if isinstance(v, (tuple, list)):
            return [conv(x) for x in v]
        return v

    return conv(spec)


def dump_spec(spec: SceneSpec) -> str:
    """Deterministic YAML text for a spec (same spec, same bytes); re-parsing first makes the numbers
    canonical (an int given for a float field is written as a float) and validates the spec."""
    canonical = spec_from_dict(spec_to_dict(spec), f"<spec {spec.name}>")
    return yaml.safe_dump(spec_to_dict(canonical), sort_keys=False, default_flow_style=None, width=100)


def save_spec(spec: SceneSpec, path: str | Path) -> None:
    """Writes atomically: a reader never sees half a file."""
    write_text_atomic(path, dump_spec(spec))


__all__ = [
    "RGB", "SCHEMA", "Box", "Chair", "Cylinder", "Floor", "Mesh", "Obstacle", "Person", "Pose2D", "SceneSpec",
    "SceneSpecError", "Table",
    "Vec2", "Vec3", "Wall", "dump_spec", "load_spec", "save_spec", "spec_from_dict", "spec_to_dict",
]
