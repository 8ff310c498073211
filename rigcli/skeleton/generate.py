"""From a mesh to a skeleton in the mesh's own frame, with the trained transformer."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from rigcli.errors import RigcliError, SkeletonError
from rigcli.preprocess.normalize import UnitCube
from rigcli.preprocess.sample import prepare_points
from rigcli.rig import Mesh, Skeleton
from rigcli.skeleton.frames import from_paper_frame, to_paper_frame
from rigcli.skeleton.model import SkeletonModelConfig, SkeletonTransformer
from rigcli.skeleton.postprocess import postprocess
from rigcli.skeleton.prior import geometric_prior
from rigcli.skeleton.tokens import decode
from rigcli.training import read_checkpoint

WEIGHTS = Path(__file__).resolve().parents[2] / "weights"


def weights_path(ordering: str) -> Path:
    return WEIGHTS / f"skeleton_{ordering}.pt"


def load_model(path: str | os.PathLike) -> tuple[SkeletonTransformer, str]:
    """The model and its ordering from a checkpoint (config inside; optimizer state ignored)."""
    weights, config = read_checkpoint(path, "skeleton")
    ordering = config.pop("ordering")
    model = SkeletonTransformer(SkeletonModelConfig(**config))
    model.load_state_dict(weights)
    return model.eval(), ordering


def generate_skeleton(
    mesh: Mesh,
    model: SkeletonTransformer,
    ordering: str,
    seed: int = 0,
    attempts: int = 4,
) -> Skeleton:
    """The model's skeleton for `mesh`, in the mesh's frame and units.

    The first attempt is greedy (as the paper); if its tokens make no skeleton, later attempts
    sample with the next seeds. Raises `RigcliError` when every attempt fails.
    """
    cloud, prior, cube = model_inputs(mesh, model, seed)
    inputs = torch.tensor(cloud, dtype=torch.float32)
    prior = None if prior is None else torch.tensor(prior, dtype=torch.float32)
    for attempt in range(attempts):
        generator = torch.Generator().manual_seed(seed + attempt)
        tokens = model.generate(inputs, prior, temperature=0.0 if attempt == 0 else 0.7, top_p=0.95,
                                generator=generator)
        try:
            skeleton = tokens_to_skeleton(tokens, ordering, cloud)
        except SkeletonError:
            continue
        joints = cube.invert(from_paper_frame(skeleton.joints))
        return Skeleton(joints, skeleton.parents, skeleton.names)
    raise RigcliError(f"the skeleton model produced no usable skeleton in {attempts} attempts")


def model_inputs(mesh: Mesh, model: SkeletonTransformer, seed: int = 0) -> tuple[np.ndarray, np.ndarray | None, UnitCube]:
    """What the model reads, in the paper's frame: points with normals `(N,6)`, a guided model's
    prior bones `(prior_bones,6)` (else None); and the unit cube that maps its skeleton back."""
    points, cube = prepare_points(mesh.vertices, mesh.faces, count=model.config.points, seed=seed)
    if not model.config.prior_bones:
        return to_paper_frame(points), None, cube
    prior = geometric_prior(mesh.vertices, mesh.faces, model.config.prior_bones)
    return to_paper_frame(points), to_paper_frame(cube.apply(prior.reshape(-1, 3)).reshape(prior.shape)), cube


def tokens_to_skeleton(tokens: list[int], ordering: str, cloud: np.ndarray) -> Skeleton:
    """The skeleton in the paper's frame from generated tokens for the point cloud `cloud` (N,6).

    The root is the first bone's parent for the hierarchical ordering, else the joint nearest the
    cloud's centroid. Raises `SkeletonError` when the tokens make no skeleton.
    """
    joints, bones = decode(tokens)
    return postprocess(joints, bones, root=0 if ordering == "hier" else None, centroid=cloud[:, :3].mean(axis=0))
