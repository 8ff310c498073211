"""The whole rigging pipeline, top to bottom: mesh in, Rig out."""

from __future__ import annotations

from rigcli.errors import RigcliError
from rigcli.rig import Mesh, Rig, Skeleton
from rigcli.skinning.geodesic import geodesic_prior


class SkeletonModelMissing(RigcliError):
    """No trained skeleton generator is installed, so a skeleton must be given."""


def rig_mesh(mesh: Mesh, skeleton: Skeleton | None = None, ordering: str = "spatial", seed: int = 0) -> Rig:
    """Rig `mesh`: skin it to `skeleton` (in the mesh's frame), or to one the trained model generates."""
    if skeleton is None:
        skeleton = make_skeleton(mesh, ordering, seed)
    else:
        check_overlap(mesh, skeleton)
    weights = geodesic_prior(mesh.vertices, mesh.faces, skeleton)
    return Rig(mesh, skeleton, weights)


def make_skeleton(mesh: Mesh, ordering: str = "spatial", seed: int = 0) -> Skeleton:
    """The shipped transformer's skeleton for `mesh`, in the mesh's frame."""
    # Imported here: torch takes a second to load, and rigging to a given skeleton never needs it.
    from rigcli.skeleton.generate import generate_skeleton, load_model, weights_path

    path = weights_path(ordering)
    if not path.is_file():
        raise SkeletonModelMissing(
            f"no skeleton model is installed for the {ordering} ordering ({path} is missing); "
            "pass a skeleton with --skeleton RIG.txt"
        )
    model, _ = load_model(path)
    return generate_skeleton(mesh, model, ordering, seed)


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
