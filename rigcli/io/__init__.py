"""Reading and writing meshes, rigs and training shards."""

import importlib

# Each name's module, imported on first use: the readers load trimesh, which `rig --help` never needs.
HOMES = {
    "load_mesh": "mesh",
    "Sample": "npz",
    "read_articulation_npz": "npz",
    "write_articulation_npz": "npz",
    "read_rignet": "rignet",
    "write_rignet": "rignet",
}
__all__ = sorted(HOMES)


def __getattr__(name: str):
    if name not in HOMES:
        raise AttributeError(f"module 'rigcli.io' has no attribute {name!r}")
    return getattr(importlib.import_module(f"rigcli.io.{HOMES[name]}"), name)
