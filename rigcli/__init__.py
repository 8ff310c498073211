"""rigcli: make static 3D models articulation-ready (skeleton + skinning + rigged GLB/FBX)."""

from rigcli.errors import InputError, RigcliError, SkeletonError

__version__ = "0.1.0"
__all__ = ["Mesh", "Rig", "Skeleton", "RigcliError", "InputError", "SkeletonError"]


def __getattr__(name: str):
    # The nouns load numpy, scipy and trimesh: imported on first use, so `rig --help` starts at once.
    if name not in ("Mesh", "Rig", "Skeleton"):
        raise AttributeError(f"module 'rigcli' has no attribute {name!r}")
    import rigcli.rig

    return getattr(rigcli.rig, name)
