"""FAKE rosidl_runtime_py.utilities (see ../README.md): message 'classes' are just their type names."""


def get_message(name: str) -> str:
    if name.count("/") != 2:
        raise ValueError(f"not a message type: {name}")
    return name
