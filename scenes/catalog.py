"""The built-in scene library, and turning a user's scene argument (a name or a file) into a spec."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from scenes.spec import SceneSpec, SceneSpecError, load_spec


def library_dir() -> Path:
    return Path(str(resources.files("scenes.library")))


def builtin_names() -> list[str]:
    """Names of the built-in scenes, sorted."""
    return sorted(p.stem for p in library_dir().glob("*.yaml"))


def resolve_scene(name_or_path: str | Path) -> SceneSpec:
    """A built-in name (e.g. 'env1_open') or the path of a SceneSpec YAML file."""
    text = str(name_or_path)
    if text in builtin_names():
        return load_spec(library_dir() / f"{text}.yaml")
    path = Path(text)
    if path.suffix.lower() in (".yaml", ".yml") or path.exists():
        return load_spec(path)
    raise SceneSpecError(text, "", f"no such scene: not a built-in ({', '.join(builtin_names())}) nor a file")
