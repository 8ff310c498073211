"""Training the landmark finder (landmarks.py) on the artist rigs of a folder (OBJ + RigNet `_rig.txt`).

Each rig is a `RigExample` (examples.py), cached in the run folder, and so are procedural humanoids
and other procedural models (rigcli.data.synth) added to them. A humanoid's landmarks are its skeleton's joints that
retargeting's name matching (rigcli.export.retarget) gives a Mixamo role, but for the hips, the joint
both up legs and the spine hang from (`hips_by_structure`); an artist's humanoid whose
names do not give the main ones has them from its skeleton's shape (rigcli.skeleton.names), and one
whose shape does not either teaches only the humanoid likelihood. Humanoids are the rigs
MANIFEST.tsv files as such, and the procedural ones. The landmark loss is the distance from each landmark to the
artist's joint as a share of the mesh's bounding-box diagonal, each pair in its nearer order.
"""

from __future__ import annotations

import csv
import logging
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from rigcli.data.synth.draft import Draft, finish
from rigcli.data.synth.generate import FAMILIES
from rigcli.data.synth.humanoid import sample_humanoid
from rigcli.errors import InputError, RigcliError
from rigcli.export.retarget import NEEDED, ancestors, named_roles
from rigcli.rig import Skeleton
from rigcli.skeleton.examples import TURNS, RigExample, example_of, held_out_split, load_rig_examples
from rigcli.skeleton.landmarks import LANDMARKS, PAIRS, LandmarkConfig
from rigcli.skeleton.frames import from_paper_frame
from rigcli.skeleton.names import SIDES, SPINE, humanoid_roles
from rigcli.skeleton.select import Selector
from rigcli.skeleton.selector_net import pad
from rigcli.skeleton.train_root import PointingHead
from rigcli.training import TrainConfig, train

log = logging.getLogger("rigcli")

SYNTH = "synth_"  # how the procedural models' names start
OTHER_SEEDS = 1_000_000  # the procedural non-humanoids' seeds, apart from the humanoids' and the test split's
SWAPPED = np.arange(len(LANDMARKS))
SWAPPED[PAIRS] = PAIRS[:, ::-1]


class LandmarkHead(PointingHead):
    """The landmarks `(B,L,3)` of each curve skeleton from its joints' selector states and
    positions, and the logit `(B,)` that it is a humanoid."""

    def __init__(self, config: LandmarkConfig) -> None:
        super().__init__(config, len(LANDMARKS))
        self.kind = nn.Sequential(nn.Linear(config.width, config.hidden), nn.GELU(), nn.Linear(config.hidden, 1))

    def forward(self, hidden: torch.Tensor, joints: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """`hidden` `(B,J,width)`, `joints` `(B,J,3)`, `mask` `(B,J)` False for padding."""
        mean = (hidden * mask[..., None]).sum(dim=1) / mask.sum(dim=1, keepdim=True)
        return self.points(hidden, joints, mask), self.kind(mean)[:, 0]


def landmark_joints(skeleton: Skeleton) -> np.ndarray | None:
    """`(L,)` the artist's joint at each landmark (-1 where none is named), the hips `hips_by_structure`,
    or None when the names of the `skeleton` (Y up) do not give a humanoid's main joints."""
    try:
        roles = named_roles(skeleton.names, skeleton.parents)
    except InputError:
        return None
    return at_landmarks(hips_by_structure(roles, skeleton))


def hips_by_structure(roles: dict[str, int], skeleton: Skeleton) -> dict[str, int]:
    """`roles` with the hips the joint both up legs and the spine hang from, as Mixamo's are: where
    the joint named so is not above both up legs (Quaternius' `Hips`, the spine's start under a
    `Body` the legs hang from), the lowest joint above both, if the head hangs from it too and it
    lies above the knees (not a control on the ground)."""
    parents = np.asarray(skeleton.parents)
    above = set.intersection(*(ancestors(parents, roles[side + "UpLeg"]) for side in SIDES))
    if roles["Hips"] in above or not above:
        return roles
    lowest = max(above, key=lambda joint: len(ancestors(parents, joint)))
    knees = [roles[side + "Leg"] for side in SIDES if side + "Leg" in roles]
    if lowest not in ancestors(parents, roles["Head"]) or (skeleton.joints[knees, 1] >= skeleton.joints[lowest, 1]).any():
        return roles
    return {**roles, "Hips": lowest}


def shape_landmark_joints(joints: np.ndarray, parents: np.ndarray) -> np.ndarray | None:
    """`(L,)` the joint at each landmark that the skeleton's shape gives (rigcli.skeleton.names;
    `joints` `(K,3)` Y-up), -1 where it gives none, or None when it is not a humanoid's."""
    roles = humanoid_roles(joints, parents)
    return at_landmarks({role: j for j, role in roles.items()}) if roles else None


def at_landmarks(roles: dict[str, int]) -> np.ndarray:
    """`(L,)` the joint of each landmark's role, -1 where none; the chest top is the highest spine joint."""
    spine = [roles[name] for name in SPINE if name in roles]
    if spine:
        roles = {**roles, "Spine2": spine[-1]}
    return np.array([roles.get(landmark, -1) for landmark in LANDMARKS])


def humanoid_names(folder: Path) -> set[str]:
    """The rigs of `folder` that its MANIFEST.tsv files in the category humanoid."""
    with open(folder / "MANIFEST.tsv", newline="") as manifest:
        return {row["name"] for row in csv.DictReader(manifest, delimiter="\t") if row["category"] == "humanoid"}


def artist_landmark_joints(skeleton: Skeleton) -> np.ndarray | None:
    """The `skeleton`'s (Y up) `landmark_joints`, else its `shape_landmark_joints`; None when neither maps."""
    joints = landmark_joints(skeleton)
    return joints if joints is not None else shape_landmark_joints(skeleton.joints, skeleton.parents)


def targets(examples: list[RigExample], humanoids: set[str]) -> list[np.ndarray | None]:
    """Each example's `artist_landmark_joints`; None for a non-humanoid or one that does not map."""
    return [artist_landmark_joints(Skeleton(from_paper_frame(e.artist[0]), e.parents, e.names)) if e.name in humanoids
            else None for e in examples]


def landmarked_humanoids(count: int):
    """`(seed, draft, rng)` of the first `count` procedural humanoids whose joint names give their
    landmarks, `rng` as `sample_humanoid` left it (`finish` goes on with it)."""
    found, seed = 0, 0
    while found < count:
        rng = np.random.default_rng(seed)
        draft = sample_humanoid(rng)
        if landmark_joints(draft.skeleton) is not None:
            yield seed, draft, rng
            found += 1
        seed += 1


def synth_examples(selector: Selector, count: int, cache: Path) -> tuple[list[RigExample], list[RigExample]]:
    """`count` procedural humanoids whose joint names give their landmarks (those with clavicles:
    the others name the upper arm a shoulder, as CMU names the clavicle), and `count` procedural
    models of the other families, that procedural bodies alone do not read as humanoids; each
    upright at a random turn, read from `cache` or made and added there."""
    examples = torch.load(cache, weights_only=False) if cache.exists() else {}

    def example(name: str, draft: Draft, rng: np.random.Generator, seed: int) -> RigExample:
        if name not in examples:
            rig = finish(draft, rng, seed, upright=1.0).rig
            examples[name] = example_of(selector, rig.mesh, rig.skeleton, rig.weights, name)
            if len(examples) % 50 == 0:
                log.info("made %d of %d procedural models", len(examples), 2 * count)
                torch.save(examples, cache)  # a long build resumes where it stopped
        return examples[name]

    humanoids = [example(f"{SYNTH}humanoid_{seed}", draft, rng, seed) for seed, draft, rng in landmarked_humanoids(count)]
    families = [family for family in FAMILIES if family != "humanoid"]
    others = []
    for i in range(count):
        family, seed = families[i % len(families)], OTHER_SEEDS + i
        rng = np.random.default_rng(seed)
        others.append(example(f"{SYNTH}{family}_{seed}", FAMILIES[family][0](rng), rng, seed))
    torch.save(examples, cache)
    return humanoids, others


def make_batch(examples: list[RigExample], joints: list[np.ndarray | None], humanoids: set[str]):
    """A function drawing `(hidden, joints, target, known, per_diagonal, humanoid, mask)` batches,
    each rig at one of its turns: half of them humanoids with landmarks, as many the artists' as
    procedural ones (the artists' conventions are what the landmarks are measured by, and they are
    fewer), and half any rig."""
    landmarked = [i for i, j in enumerate(joints) if j is not None]
    procedural = [i for i in landmarked if examples[i].name.startswith(SYNTH)]
    groups = [group for group in ([i for i in landmarked if i not in procedural], procedural) if group]

    def batch(generator: torch.Generator, size: int) -> tuple[torch.Tensor, ...]:
        half = size // 2
        counts = [half // len(groups)] * len(groups)
        counts[-1] += half - sum(counts)
        chosen = [group[i] for group, count in zip(groups, counts)
                  for i in torch.randint(len(group), (count,), generator=generator).tolist()]
        chosen += torch.randint(len(examples), (size - half,), generator=generator).tolist()
        turns = torch.randint(TURNS, (size,), generator=generator).tolist()
        picked = [(examples[i], joints[i], t) for i, t in zip(chosen, turns)]
        hidden, positions, mask = pad([[e.hidden[t] for e, _, t in picked], [e.joints[t] for e, _, t in picked]])
        known = np.array([j >= 0 if j is not None else np.zeros(len(LANDMARKS), bool) for _, j, _ in picked])
        target = np.array([e.artist[t][np.maximum(j, 0)] if j is not None else np.zeros((len(LANDMARKS), 3), np.float32)
                           for e, j, t in picked])
        return (hidden, positions, torch.as_tensor(target), torch.as_tensor(known),
                torch.tensor([e.per_diagonal for e, _, _ in picked]),
                torch.tensor([float(e.name in humanoids) for e, _, _ in picked]), mask)

    return batch


def landmark_distances(found: torch.Tensor, target: torch.Tensor, known: torch.Tensor,
                       per_diagonal: torch.Tensor) -> torch.Tensor:
    """`(B,L)` each known landmark's distance to the artist's joint as a share of the diagonal (0
    where unknown), each pair in whichever order brings it nearer."""
    straight = (found - target).norm(dim=-1) * known
    crossed = (found[:, torch.as_tensor(SWAPPED)] - target).norm(dim=-1) * known
    pairs = torch.as_tensor(PAIRS)
    keep = (straight[:, pairs].sum(-1) <= crossed[:, pairs].sum(-1))[..., None]
    distances = straight.clone()
    distances[:, pairs] = torch.where(keep, straight[:, pairs], crossed[:, pairs])
    return distances * per_diagonal[:, None]


def landmark_loss(model: LandmarkHead, inputs: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """The mean distance of the known landmarks, plus the humanoid classification's cross-entropy."""
    hidden, joints, target, known, per_diagonal, humanoid, mask = inputs
    found, logit = model(hidden, joints, mask)
    distances = landmark_distances(found, target, known, per_diagonal)
    return distances.sum() / known.sum().clamp(min=1) + nn.functional.binary_cross_entropy_with_logits(logit, humanoid)


def validation(examples: list[RigExample], joints: list[np.ndarray | None], humanoids: set[str]):
    """Unturned: the mean landmark distance over the held-out humanoids with landmarks, the share
    of the main (retargeting's needed) landmarks within 5% of the diagonal, and the rigs classified right."""
    main = torch.tensor([landmark in ("Hips", "Head", *NEEDED) for landmark in LANDMARKS])

    def validate(model: LandmarkHead) -> dict[str, float]:
        device = next(model.parameters()).device
        distances, right = [], 0
        with torch.no_grad():
            for e, j in zip(examples, joints):
                found, logit = model(*(t.to(device) for t in pad([[e.hidden[0]], [e.joints[0]]])))
                right += int((logit.item() > 0) == (e.name in humanoids))
                if j is not None:
                    known = torch.as_tensor(j >= 0)[None]
                    d = landmark_distances(found.cpu(), torch.as_tensor(e.artist[0][np.maximum(j, 0)])[None], known,
                                           torch.tensor([e.per_diagonal]))[0]
                    distances.append(d[known[0] & main].numpy())
        flat = np.concatenate(distances) if distances else np.zeros(0)
        return {"landmarks": float(flat.mean()) if len(flat) else 0.0, "within_5%": float((flat <= 0.05).mean()) if len(flat) else 0.0,
                "humanoids": len(distances), "classified": right, "of": len(examples)}

    return validate


def train_landmarks(folder: Path, selector: Selector, out: Path, model_config: LandmarkConfig, config: TrainConfig,
                    device: str = "cpu", validation_percent: int = 20, exclude: tuple[str, ...] = (),
                    init: Path | None = None, synth: int = 0) -> Path:
    """Train on the rigs of `folder` but those whose name starts with an `exclude` prefix and the
    `validation_percent` held out as the selector's were, and on `synth` procedural humanoids;
    returns the last checkpoint."""
    out.mkdir(parents=True, exist_ok=True)
    examples = load_rig_examples(selector, folder, exclude, out / "examples.pt")
    training, held_out = held_out_split(examples, validation_percent)
    procedural, others = synth_examples(selector, synth, out / "synth.pt") if synth else ([], [])
    training += procedural + others
    humanoids = humanoid_names(folder) | {e.name for e in procedural}
    joints = targets(training, humanoids)
    if not any(j is not None for j in joints):
        raise RigcliError(f"no humanoid under {folder} has joint names that give its landmarks")
    log.info("%d rigs to train on (%d humanoids with landmarks), %d held out", len(training),
             sum(j is not None for j in joints), len(held_out))
    torch.manual_seed(config.seed)
    return train(LandmarkHead(model_config), {"kind": "landmarks", **model_config.to_dict()},
                 make_batch(training, joints, humanoids), validation(held_out, targets(held_out, humanoids), humanoids),
                 config, out, device, objective=landmark_loss, init=init)
