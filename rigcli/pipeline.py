"""The whole rigging pipeline, top to bottom: mesh in, Rig out."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from rigcli.errors import RigcliError
from rigcli.rig import Mesh, Rig, Skeleton
from rigcli.skinning.geodesic import geodesic_prior

if TYPE_CHECKING:
    from rigcli.skeleton.model import SkeletonTransformer
    from rigcli.skeleton.select import JointSelector
    from rigcli.skinning.model import SkinningDenoiser

SKINNINGS = ("diffusion", "prior")
GENERATORS = ("transformer", "geometric")
# Skeletons the transformer draws per mesh, the curve skeleton's joints they agree on kept: on
# data/rigged 8 draws score CD-J2J 5.6 where one greedy sequence scores 11.3 (weights/README.md).
SAMPLES = 8


class ModelMissing(RigcliError):
    """A trained model the pipeline needs is not installed."""


@dataclass
class Rigger:
    """The pipeline with its trained models, each loaded on first use and then kept, so a batch
    worker that rigs many files loads them once."""

    ordering: str = "spatial"
    seed: int = 0
    skinning: str = "diffusion"
    generator: str = "transformer"
    samples: int = SAMPLES

    def rig(self, mesh: Mesh, skeleton: Skeleton | None = None) -> Rig:
        """Rig `mesh`: skin it to `skeleton` (in the mesh's frame), or to one the model generates."""
        if skeleton is None:
            skeleton = self.skeleton(mesh)
        else:
            check_overlap(mesh, skeleton)
        return Rig(mesh, skeleton, self.weights(mesh, skeleton))

    def weights(self, mesh: Mesh, skeleton: Skeleton) -> np.ndarray:
        """`(V,J)` skinning weights: the geodesic prior, refined by the diffusion model unless
        `skinning` is "prior"."""
        prior = geodesic_prior(mesh.vertices, mesh.faces, skeleton)
        if self.skinning == "prior":
            return prior
        from rigcli.skinning.predict import diffusion_weights

        return diffusion_weights(mesh, skeleton, prior, self.skinning_model, self.seed)

    def skeleton(self, mesh: Mesh) -> Skeleton:
        """A skeleton for `mesh` in the mesh's frame: the shipped transformer's, or with `generator`
        "geometric" the mesh's simplified curve skeleton (no model; see rigcli.skeleton.geometric)."""
        if self.generator == "geometric":
            from rigcli.skeleton.geometric import geometric_skeleton

            return geometric_skeleton(mesh.vertices, mesh.faces)
        from rigcli.skeleton.generate import generate_skeleton

        return generate_skeleton(mesh, self.skeleton_model, self.ordering, self.seed, self.samples,
                                 selector=self.joint_selector)

    @cached_property
    def skeleton_model(self) -> SkeletonTransformer:
        # Imported here: torch takes a second to load, and rigging to a given skeleton never needs it.
        from rigcli.skeleton.generate import load_model, weights_path

        path = weights_path(self.ordering)
        if not path.is_file():
            raise ModelMissing(
                f"no skeleton model is installed for the {self.ordering} ordering ({path} is missing); "
                "give one yourself (rig --skeleton RIG.txt, rig-batch --skeletons DIR)"
            )
        return load_model(path)[0]

    @cached_property
    def joint_selector(self) -> JointSelector | None:
        """The shipped joint selector, or None where weights/selector.pt is missing."""
        from rigcli.skeleton.select import installed_selector

        return installed_selector()

    @cached_property
    def skinning_model(self) -> SkinningDenoiser:
        from rigcli.skinning.predict import WEIGHTS, load_denoiser

        if not WEIGHTS.is_file():
            raise ModelMissing(f"no skinning model is installed ({WEIGHTS} is missing); use --skinning prior")
        return load_denoiser(WEIGHTS)


def rig_mesh(mesh: Mesh, skeleton: Skeleton | None = None, ordering: str = "spatial", seed: int = 0,
             skinning: str = "diffusion") -> Rig:
    """Rig one mesh (see `Rigger.rig`)."""
    return Rigger(ordering, seed, skinning).rig(mesh, skeleton)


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
    if outside.any():
        far = [skeleton.names[j] for j in np.flatnonzero(outside)]
        logging.getLogger("rigcli").warning(
            "%d of %d joints lie far outside the mesh: %s", len(far), len(skeleton),
            ", ".join(far[:10]) + (", ..." if len(far) > 10 else ""),
        )
