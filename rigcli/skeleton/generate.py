"""From a mesh to a skeleton in the mesh's own frame, with the trained transformer."""

from __future__ import annotations

import os

import numpy as np
import torch
from scipy.spatial import cKDTree

from rigcli.errors import RigcliError, SkeletonError
from rigcli.geometry import chamfer
from rigcli.models import read_checkpoint
from rigcli.preprocess.normalize import UnitCube
from rigcli.preprocess.sample import prepare_points
from rigcli.rig import Mesh, Skeleton
from rigcli.skeleton.frames import from_paper_frame, to_paper_frame
from rigcli.skeleton.model import SkeletonModelConfig, SkeletonTransformer
from rigcli.skeleton.postprocess import postprocess, prune
from rigcli.skeleton.geometric import geometric_skeleton
from rigcli.skeleton.prior import onto_curve, prior_bones
from rigcli.skeleton.select import JointSelector, select_joints
from rigcli.skeleton.tokens import BINS, decode

# Of sampled skeletons: sampling beats greedy decoding, and for the vote over several draws 1.2 beat
# 1.0 on the tuning sets, keeping a joint or two more (weights/README.md).
TEMPERATURE, TOP_P = 1.2, 0.95
# Added to the copy gate's logit when sampling: the CPU-trained gate copies from the curve skeleton
# less than pays. Chosen on the procedural split and data/train's held-out models (weights/README.md).
COPY_BOOST = 2.0
# Of several draws, a curve-skeleton joint stays when a quarter of them put a joint within 6 bins of
# it (`vote`). Chosen on the same two sets among 16 settings: a radius of 4 or 6 bins, a quarter or a half,
# 8 or 16 draws, leaves kept or not.
AGREEMENT_RADIUS, AGREEMENT_SHARE = 6 / BINS, 0.25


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
    draws: int = 1,
    attempts: int = 4,
    selector: JointSelector | None = None,
    points: tuple[np.ndarray, UnitCube] | None = None,
    solid: tuple[np.ndarray, np.ndarray, float] | None = None,
) -> Skeleton:
    """The model's skeleton for `mesh`, in the mesh's frame and units.

    With `draws` 1 the first attempt is greedy, as the paper decodes; with more, each attempt
    samples that many sequences side by side and keeps the curve skeleton's joints the draws agree
    on (`choose`). Greedy decoding of a model trained on two cores piles joints into one limb;
    sampling spreads them, and the curve skeleton, which knows where the limbs are, holds what
    they agree on together. With a `selector` (select.py), only the curve joints it keeps, moved
    where it says, are candidates for that agreement. Later attempts sample with the next seeds.
    `points` and `solid` are the mesh's, where they are made already (see `model_inputs`).
    Raises `RigcliError` when every attempt fails.
    """
    cloud, curve, cube = model_inputs(mesh, model, seed, points, solid)
    candidates = curve if selector is None else select_joints(selector, curve, cloud)
    for attempt in range(attempts):
        sequences = draw(model, cloud, curve, draws, seed + attempt, greedy=draws == 1 and attempt == 0)
        skeleton = choose(sequences, ordering, cloud, curve, candidates)
        if skeleton is not None:
            return Skeleton(cube.invert(from_paper_frame(skeleton.joints)), skeleton.parents, skeleton.names)
    raise RigcliError(f"the skeleton model produced no usable skeleton in {attempts} attempts")


def model_inputs(
    mesh: Mesh,
    model: SkeletonTransformer,
    seed: int = 0,
    points: tuple[np.ndarray, UnitCube] | None = None,
    solid: tuple[np.ndarray, np.ndarray, float] | None = None,
) -> tuple[np.ndarray, Skeleton, UnitCube]:
    """In the paper's frame: the points with normals `(N,6)` the model reads and the mesh's curve
    skeleton (a guided model's prior, and the judge among samples); and the unit cube that maps a
    skeleton back to the mesh. `points` is the mesh's `prepare_points` for the model, and `solid`
    its `solid_voxels` for the curve skeleton, where they are made already."""
    if points is None:
        points = prepare_points(mesh.vertices, mesh.faces, count=model.config.points, seed=seed)
    points, cube = points
    curve = geometric_skeleton(mesh.vertices, mesh.faces, solid=solid)
    return to_paper_frame(points), Skeleton(to_paper_frame(cube.apply(curve.joints)), curve.parents, curve.names), cube


def draw(model: SkeletonTransformer, cloud: np.ndarray, curve: Skeleton, count: int, seed: int,
         greedy: bool = False) -> list[list[int]]:
    """`count` token sequences for the point cloud, sampled with `seed` (or one greedy sequence)."""
    return model.generate(torch.tensor(cloud, dtype=torch.float32), prior_input(model, curve), count=1 if greedy else count,
                          temperature=0.0 if greedy else TEMPERATURE, top_p=TOP_P,
                          generator=torch.Generator().manual_seed(seed), copy_boost=0.0 if greedy else COPY_BOOST)


def prior_input(model: SkeletonTransformer, curve: Skeleton) -> torch.Tensor | None:
    """A guided model's prior: the curve skeleton's longest bones `(prior_bones,6)`; else None."""
    if not model.config.prior_bones:
        return None
    return torch.tensor(prior_bones(curve, model.config.prior_bones), dtype=torch.float32)


def choose(sequences: list[list[int]], ordering: str, cloud: np.ndarray, curve: Skeleton,
           candidates: Skeleton | None = None) -> Skeleton | None:
    """One skeleton from the sequences drawn for a mesh, their joints settled onto its curve
    skeleton: with several, the `candidates` joints (the curve skeleton's, or those a selector
    kept and moved) they agree on (`vote`); with one, or on a blob's curve skeleton (shorter than
    the agreement's radius), or where too little is agreed on, the draw whose joints are nearest
    (Chamfer) the candidates. None when no sequence makes a skeleton."""
    candidates = curve if candidates is None else candidates
    skeletons = []
    for tokens in sequences:
        try:
            skeletons.append(tokens_to_skeleton(tokens, ordering, cloud, curve))
        except SkeletonError:
            continue
    if not skeletons:
        return None
    curve_length = np.linalg.norm(np.subtract(*curve.joints[curve.bones.T]), axis=1).sum()
    if len(skeletons) > 1 and curve_length > AGREEMENT_RADIUS:  # a blob's is shorter: all of it is near any joint
        skeleton = vote(skeletons, candidates)
        if skeleton is not None:
            return skeleton
    return min(skeletons, key=lambda skeleton: chamfer(skeleton.joints, candidates.joints))


def vote(skeletons: list[Skeleton], curve: Skeleton, radius: float = AGREEMENT_RADIUS,
         share: float = AGREEMENT_SHARE) -> Skeleton | None:
    """The curve skeleton kept to the joints that at least `share` of the `skeletons` put a joint
    within `radius` of, and to its root and branch points, which hold the tree together; a dropped
    joint's children hang from its nearest kept ancestor. None when fewer than two joints stay.

    Each draw of the CPU-trained model misses joints the others have or adds some, and keeping one
    draw keeps its mistakes; what a quarter of them agree on is kept, which scores better than the
    draw nearest the curve skeleton (weights/README.md).
    """
    support = sum(cKDTree(skeleton.joints).query(curve.joints)[0] < radius for skeleton in skeletons)
    kept = prune(curve, support >= share * len(skeletons))
    return kept if len(kept) >= 2 else None


def tokens_to_skeleton(tokens: list[int], ordering: str, cloud: np.ndarray, curve: Skeleton | None = None) -> Skeleton:
    """The skeleton in the paper's frame from generated tokens for the point cloud `cloud` (N,6).

    With the mesh's `curve` skeleton, the joints first settle onto its bones (`onto_curve`; joints
    that meet there merge), unless they would all merge into one. The root is the first bone's parent
    for the hierarchical ordering, else the joint nearest the cloud's centroid. Raises
    `SkeletonError` when the tokens make no skeleton.
    """
    joints, bones = decode(tokens)
    root, centroid = 0 if ordering == "hier" else None, cloud[:, :3].mean(axis=0)
    if curve is not None:
        try:
            return postprocess(onto_curve(joints, curve), bones, root, centroid)
        except SkeletonError:
            pass  # a blob's curve skeleton can be one bone shorter than a merge: keep the joints as drawn
    return postprocess(joints, bones, root, centroid)
