"""SceneSpec: the YAML schema, its error messages, and the built-in library."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from scenes.catalog import builtin_names, library_dir, resolve_scene
from scenes.geometry import ClearanceMap, robot_footprint
from scenes.spec import SCHEMA, Box, Cylinder, SceneSpecError, dump_spec, load_spec, save_spec, spec_from_dict

PAPER_ENVS = {"env1_open", "env2_office", "env3_cafe"}
REAL_SCENARIOS = {"real_a_two_boxes_wall", "real_b_more_obstacles", "real_c_cluttered_room", "real_d_dynamic_arena"}


def write(tmp_path: Path, data) -> Path:
    path = tmp_path / "scene.yaml"
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


def minimal(**extra):
    return {"name": "t", "schema": SCHEMA, **extra}


def test_library_has_the_paper_environments_and_the_four_real_scenarios():
    assert set(builtin_names()) == PAPER_ENVS | REAL_SCENARIOS


@pytest.mark.parametrize("name", sorted(PAPER_ENVS | REAL_SCENARIOS))
def test_builtin_scene_yaml_round_trips_byte_identically(name):
    path = library_dir() / f"{name}.yaml"
    spec = load_spec(path)
    assert dump_spec(spec) == path.read_text()
    assert spec.name == name


@pytest.mark.parametrize("name", sorted(PAPER_ENVS | REAL_SCENARIOS))
def test_builtin_robot_start_is_collision_free_with_margin(name):
    spec = resolve_scene(name)
    assert ClearanceMap(spec).distance(robot_footprint(spec.robot_start, 0.43, 0.37)) > 0.2


def test_env1_is_a_10_by_10_m_world_with_few_obstacles():
    spec = resolve_scene("env1_open")
    xs = [x for w in spec.walls for x in (w.start[0], w.end[0])]
    inner = max(xs) - min(xs) - spec.walls[0].thickness
    assert inner == pytest.approx(10.0)
    assert 3 <= len(spec.obstacles) <= 10


def test_office_has_more_walls_than_the_open_world_and_a_narrow_corridor():
    office = resolve_scene("env2_office")
    assert len(office.walls) > 3 * len(resolve_scene("env1_open").walls)
    # The robot starts in the corridor: narrow on both sides, open ahead.
    clearance = ClearanceMap(office).distance(robot_footprint(office.robot_start, 0.43, 0.37))
    assert 0.2 < clearance < 0.8


def test_dynamic_arena_is_4_by_4_m_with_two_boxes():
    spec = resolve_scene("real_d_dynamic_arena")
    assert spec.floor.size[0] == pytest.approx(4.4)
    assert sum(isinstance(o, Box) for o in spec.obstacles) == 2


def test_negative_size_error_names_file_and_field_path(tmp_path):
    path = write(tmp_path, minimal(obstacles=[{"shape": "box", "center": [0, 1], "size": [1, 1, 1]},
                                              {"shape": "box", "center": [0, 1], "size": [1, -2, 1]}]))
    with pytest.raises(SceneSpecError) as e:
        load_spec(path)
    assert str(path) in str(e.value)
    assert e.value.path == "obstacles[1].size[1]"


def test_unknown_field_is_rejected_with_its_path(tmp_path):
    path = write(tmp_path, minimal(robot_start={"x": 0, "y": 0, "heading": 1}))
    with pytest.raises(SceneSpecError) as e:
        load_spec(path)
    assert e.value.path == "robot_start.heading"


def test_unknown_obstacle_shape_names_the_shape_field(tmp_path):
    path = write(tmp_path, minimal(obstacles=[{"shape": "cone", "center": [0, 0]}]))
    with pytest.raises(SceneSpecError) as e:
        load_spec(path)
    assert e.value.path == "obstacles[0].shape"
    assert "cylinder" in e.value.message


def test_missing_required_field_is_named(tmp_path):
    path = write(tmp_path, minimal(obstacles=[{"shape": "cylinder", "center": [0, 0], "radius": 0.2}]))
    with pytest.raises(SceneSpecError, match="required") as e:
        load_spec(path)
    assert e.value.path == "obstacles[0].height"


def test_wrong_type_is_reported_with_the_value(tmp_path):
    path = write(tmp_path, minimal(walls=[{"start": [0, 0], "end": "far away"}]))
    with pytest.raises(SceneSpecError, match="far away") as e:
        load_spec(path)
    assert e.value.path == "walls[0].end"


def test_invalid_yaml_reports_file_and_line(tmp_path):
    path = write(tmp_path, "name: t\nobstacles: [\n  {shape: box\n")
    with pytest.raises(SceneSpecError, match=r"invalid YAML: line \d+") as e:
        load_spec(path)
    assert str(path) in str(e.value)


def test_unsupported_schema_version_is_refused(tmp_path):
    path = write(tmp_path, {"name": "t", "schema": "tracktwin/scene@99"})
    with pytest.raises(SceneSpecError) as e:
        load_spec(path)
    assert e.value.path == "schema"


def test_unknown_scene_name_lists_the_builtins():
    with pytest.raises(SceneSpecError, match="env1_open"):
        resolve_scene("no_such_scene")


def test_save_spec_writes_a_loadable_file_and_leaves_no_temp_file(tmp_path):
    spec = spec_from_dict(minimal(obstacles=[{"shape": "cylinder", "center": [1, 2], "radius": 0.3,
                                              "height": 1.0}]))
    out = tmp_path / "s.yaml"
    save_spec(spec, out)
    assert load_spec(out) == spec
    assert isinstance(load_spec(out).obstacles[0], Cylinder)
    assert [p.name for p in tmp_path.iterdir()] == ["s.yaml"]
