"""Scene specs: the typed, versioned SceneSpec and its YAML form, the built-in library, footprints and maps.

No SAPIEN and no torch here, so specs can be read and checked anywhere.
"""
