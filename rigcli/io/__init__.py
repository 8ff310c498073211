"""Reading and writing meshes, rigs and training shards."""

from rigcli.io.mesh import SUPPORTED_EXTENSIONS, load_mesh
from rigcli.io.npz import Sample, read_articulation_npz, write_articulation_npz
from rigcli.io.rignet import read_rignet, write_rignet

__all__ = [
    "SUPPORTED_EXTENSIONS",
    "Sample",
    "load_mesh",
    "read_articulation_npz",
    "read_rignet",
    "write_articulation_npz",
    "write_rignet",
]
