"""Procedural scenes: every family yields valid, reproducible, varied specs; bad requests fail clearly."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import pytest
import shapely
import trimesh
import yaml

from scenes.generate import (
    FAMILIES,
    GENERATOR_VERSION,
    GeneratorConfig,
    GeneratorError,
    generate_one,
    generator_version,
    reachable_area,
    validate,
)
from scenes.geometry import ClearanceMap, obstacle_envelope, robot_footprint, wall_footprint
from scenes.spec import Chair, Mesh, Table, dump_spec, load_spec, spec_from_dict

SEEDS = range(4)


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_every_generated_scene_is_valid(family):
    for i in SEEDS:
        spec = generate_one(family, 11, i)
        walls = shapely.union_all([wall_footprint(w) for w in spec.walls])
        assert not any(obstacle_envelope(spec, o).intersects(walls) for o in spec.obstacles)
        assert ClearanceMap(spec).distance(robot_footprint(spec.robot_start, 0.43, 0.37)) >= 0.3
        assert reachable_area(spec) >= 2.0
        assert validate(spec, GeneratorConfig(), 2.0) == ""


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_same_family_seed_and_index_give_identical_bytes_and_record_provenance(family):
    a, b = dump_spec(generate_one(family, 5, 2)), dump_spec(generate_one(family, 5, 2))
    assert a == b
    spec = generate_one(family, 5, 2)
    assert spec.seed == 5 and f"family={family}" in spec.generator
    assert f"generate/{generator_version(family)} " in spec.generator


def straight_run_before_contact(spec, reach: float = 3.0, step: float = 0.02) -> float:
    """Independent of ClearanceMap: slide the robot's footprint forward until shapely sees it touch."""
    import math

    from scenes.geometry import footprints
    from scenes.spec import Pose2D

    solid = shapely.union_all(footprints(spec))
    p, d = spec.robot_start, 0.0
    while d < reach:
        ahead = Pose2D(p.x + math.cos(p.yaw) * (d + step), p.y + math.sin(p.yaw) * (d + step), p.yaw)
        if robot_footprint(ahead, 0.43, 0.37).intersects(solid):
            return d
        d += step
    return reach


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_every_start_faces_room_to_turn_away(family):
    # The robot never stops and turns at 30 deg/s at most: a start facing a wall under 1.5 m away is lost.
    for i in SEEDS:
        assert straight_run_before_contact(generate_one(family, 1000, i)) >= 1.5 - 0.02, (family, i)


def test_a_start_drawn_facing_a_wall_is_turned_in_place_and_the_scene_is_otherwise_kept():
    spec = generate_one("open_few", 1000, 14)  # drawn at yaw 1.662, 0.45 m from the north wall
    assert (spec.robot_start.x, spec.robot_start.y) == (-3.881, 3.515)
    assert spec.robot_start.yaw != 1.662 and straight_run_before_contact(spec) >= 1.48
    assert validate(spec, GeneratorConfig(), 2.0) == ""
    facing_wall = dataclasses.replace(spec, robot_start=dataclasses.replace(spec.robot_start, yaw=1.662))
    assert straight_run_before_contact(facing_wall) < 0.5
    assert "faces an obstacle 0.4" in validate(facing_wall, GeneratorConfig(), 2.0)


def test_different_indices_give_different_scenes():
    texts = {dump_spec(generate_one("open_many", 0, i)) for i in range(5)}
    assert len(texts) == 5


def test_cafe_has_tables_chairs_and_walking_persons():
    spec = generate_one("cafe", 0, 0)
    assert any(isinstance(o, Table) for o in spec.obstacles) and any(isinstance(o, Chair) for o in spec.obstacles)
    assert 2 <= len(spec.persons) <= 4
    assert all(0.5 <= p.speed <= 1.5 for p in spec.persons)


def test_persons_yield_as_their_family_has_it_unless_told_and_the_scene_is_otherwise_the_same():
    plain = generate_one("cafe", 0, 2, GeneratorConfig(persons_yield=False))
    yielding = generate_one("cafe", 0, 2)
    assert plain.persons and not any(p.yields for p in plain.persons) and all(p.yields for p in yielding.persons)
    assert dataclasses.replace(yielding, persons=plain.persons) == plain
    assert spec_from_dict(yaml.safe_load(dump_spec(yielding))) == yielding
    arena = generate_one("arena", 0, 3)  # the real scenario (d) it mirrors: the person crosses regardless
    assert not any(p.yields for p in arena.persons)
    assert all(p.yields for p in generate_one("arena", 0, 3, GeneratorConfig(persons_yield=True)).persons)


def test_a_family_whose_scenes_changed_names_its_own_generator_version_and_the_others_keep_theirs():
    assert generator_version("cafe") == "1.2" and generate_one("cafe", 0, 0).generator.startswith(
        "tracktwin.scenes.generate/1.2 family=cafe")
    assert generator_version("open_few") == GENERATOR_VERSION == "1.1"
    assert generate_one("open_few", 0, 0).generator.startswith("tracktwin.scenes.generate/1.1 family=open_few")


def test_arena_is_4_by_4_with_two_boxes_and_one_crossing_person():
    spec = generate_one("arena", 0, 3)
    assert len(spec.obstacles) == 2 and len(spec.persons) == 1
    xs = [w.start[0] for w in spec.walls]
    assert max(xs) - min(xs) == pytest.approx(4.15)


def test_office_has_rooms_doors_and_starts_in_the_corridor():
    spec = generate_one("office", 0, 0)
    assert len(spec.walls) > 12
    assert reachable_area(spec) > 30  # doors connect the rooms to the corridor


def test_user_meshes_are_placed_and_scaled(tmp_path):
    path = tmp_path / "crate.stl"
    trimesh.creation.box(extents=[2.0, 1.0, 1.0]).export(path)
    config = GeneratorConfig(meshes=(str(path),), mesh_size=(0.4, 0.6))
    specs = [generate_one("cluttered", 0, i, config) for i in range(4)]
    meshes = [o for s in specs for o in s.obstacles if isinstance(o, Mesh)]
    assert meshes
    for m in meshes:
        x0, y0, x1, y1 = obstacle_envelope(specs[0], m).bounds
        assert 0.35 < max(x1 - x0, y1 - y0) < 0.75


def test_generated_files_load_back(tmp_path):
    out = tmp_path / "gen"
    run = subprocess.run([sys.executable, "-m", "twin.cli", "scenes", "generate", "--family", "office", "--count",
                          "3", "--seed", "2", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    files = sorted(out.glob("*.yaml"))
    assert len(files) == 3 and (out / "contact_sheet.png").stat().st_size > 1000
    assert "scene" in run.stderr  # progress bar
    assert load_spec(files[0]).generator.startswith("tracktwin.scenes.generate/")
    again = tmp_path / "again"
    subprocess.run([sys.executable, "-m", "twin.cli", "scenes", "generate", "--family", "office", "--count", "3",
                    "--seed", "2", "--out", str(again)], capture_output=True, timeout=300, check=True)
    assert [f.read_bytes() for f in files] == [f.read_bytes() for f in sorted(again.glob("*.yaml"))]


def test_unknown_family_is_rejected():
    with pytest.raises(GeneratorError, match="unknown family 'pizza'"):
        generate_one("pizza", 0, 0)


def test_missing_mesh_file_is_rejected_naming_it(tmp_path):
    with pytest.raises(GeneratorError, match=r"nope\.obj: mesh file not found"):
        generate_one("cluttered", 0, 0, GeneratorConfig(meshes=(str(tmp_path / "nope.obj"),)))
    run = subprocess.run([sys.executable, "-m", "twin.cli", "scenes", "generate", "--family", "cluttered",
                          "--out", str(tmp_path / "o"), "--mesh", str(tmp_path / "nope.obj")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and "nope.obj" in run.stderr and "Traceback" not in run.stderr


def test_mesh_size_range_with_min_above_max_is_rejected():
    with pytest.raises(GeneratorError, match="mesh_size"):
        generate_one("cluttered", 0, 0, GeneratorConfig(mesh_size=(0.9, 0.2)))
