"""FAKE rosidl_runtime_py (see ../README.md)."""
