"""The whole rigging pipeline, top to bottom: mesh in, Rig out."""

from __future__ import annotations

import numpy as np

from rigcli.errors import RigcliError
from rigcli.rig import Mesh, Rig, Skeleton
from rigcli.skinning.geodesic import geodesic_prior


class SkeletonModelMissing(RigcliError):
    """No trained skeleton generator is installed, so a skeleton must be given."""


def rig_mesh(mesh: Mesh, skeleton: Skeleton | None = None) -> Rig:
    """Rig `mesh`: with `skeleton` (in the mesh's frame) skin it; without, a skeleton must be generated."""
    if skeleton is None:
        raise SkeletonModelMissing(
            "no skeleton model is installed yet; pass a skeleton with --skeleton RIG.txt"
        )
    check_overlap(mesh, skeleton)
    weights = geodesic_prior(mesh.vertices, mesh.faces, skeleton)
    return Rig(mesh, skeleton, weights)


def check_overlap(mesh: Mesh, skeleton: Skeleton) -> None:
    """A skeleton from another frame or unit (metres vs centimetres, Z-up vs Y-up) is a user error."""
    low, high = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    slack = 0.25 * (high - low).max()
    outside = ((skeleton.joints < low - slack) | (skeleton.joints > high + slack)).any(axis=1)
    if outside.mean() > 0.5:
        raise RigcliError(
            f"{int(outside.sum())} of {len(skeleton)} joints lie far outside the mesh: "
            "is the skeleton in the same units and axes as the mesh?"
        )
