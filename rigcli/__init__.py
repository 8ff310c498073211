"""rigcli: make static 3D models articulation-ready (skeleton + skinning + rigged GLB/FBX)."""

from rigcli.errors import InputError, RigcliError, SkeletonError
from rigcli.rig import Mesh, Rig, Skeleton

__version__ = "0.1.0"
__all__ = ["Mesh", "Rig", "Skeleton", "RigcliError", "InputError", "SkeletonError"]
