"""The whole rigging pipeline, top to bottom: mesh in, Rig out."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rigcli.choices import Y_UP_EXTENSIONS
from rigcli.errors import ModelMissing, RigcliError
from rigcli.export.formats import write_rig
from rigcli.export.retarget import retarget
from rigcli.io.atomic import all_or_none
from rigcli.io.bvh import Motion
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet, write_rignet
from rigcli.models import landmarks_path, root_path, selector_path, up_path
from rigcli.preprocess.orient import up_turn
from rigcli.preprocess.prepared import Prepared
from rigcli.rig import Mesh, Rig, Skeleton
from rigcli.skeleton.names import mixamo_names
from rigcli.skeleton.order import ordered
from rigcli.skinning import heat
from rigcli.skinning.heat import skinning_prior
from rigcli.stages import stage

if TYPE_CHECKING:
    from rigcli.preprocess.up_scorer import UpScorer
    from rigcli.skeleton.landmarks import LandmarkFinder
    from rigcli.skeleton.root import RootFinder
    from rigcli.skeleton.select import Selector

log = logging.getLogger("rigcli")

# A turn the up scorer is unsure of is taken where the body then stands as a humanoid this surely:
# laid on a side, animals and machines read as one at the landmark finder's own threshold.
STANDING_HUMANOID = 0.99


@dataclass
class Rigger:
    """The pipeline with its trained models, each loaded on first use and then kept, so a batch
    worker that rigs many files loads them once. The models are the shipped ones (rigcli.models)
    unless a checkpoint is given."""

    ordering: str = "spatial"
    seed: int = 0
    generator: str = "learned"
    naming: str = "generic"
    up: str | None = None  # the input's up axis, or "auto": the up scorer's guess; None: as `up_axis` says
    template: str = "none"  # "mixamo": Mixamo's skeleton placed by the landmark finder; "auto": on humanoids
    selector_checkpoint: Path | None = None
    landmarks_checkpoint: Path | None = None
    template_turns: int = 8  # the landmark finder reads the body at this many turns about the vertical, averaged

    def rig_file(
        self, source: Path, outputs: Sequence[Path] = (), skeleton: Path | None = None, motion: Motion | None = None,
        *, skeleton_only: Path | None = None, preview: Path | None = None, max_influences: int = 4,
        demo_animation: bool = False,
    ) -> Rig | None:
        """The whole pipeline, as `rig` and every batch worker run it: the mesh file `source` rigged
        to the RigNet `skeleton` (in its frame), or to one generated, and written to `outputs` (the
        skeleton alone to `skeleton_only`, a picture to `preview`), `motion` played on it. The
        outputs appear together when it returns, or none of them. The rig, or None when only the
        skeleton is asked for (then nothing is skinned)."""
        with stage("loading"):
            mesh = self.upright(load_mesh(source), source)
            given = read_rignet(skeleton)[0] if skeleton is not None else None
        prepared = Prepared(mesh)  # what the skeleton and the weights both use
        bones = self.skeleton(mesh, given, prepared)
        # A clip the rig cannot play fails before the skinning's work.
        clip = retarget(motion, bones) if motion is not None else None
        rig = self.bind(mesh, bones, prepared) if outputs or preview is not None else None
        with all_or_none():
            with stage("writing"):
                if skeleton_only is not None:
                    write_rignet(skeleton_only, bones.rotated(mesh.turn.T))  # in the input's frame
                for path in outputs:
                    path.parent.mkdir(parents=True, exist_ok=True)  # a batch mirrors its input's folders
                    write_rig(path, rig, max_influences=max_influences, demo_animation=demo_animation, motion=clip)
            if preview is not None:
                from rigcli.export.preview import render_preview  # on use: PIL is for pictures only

                with stage("preview"):
                    render_preview(rig, preview)
        return rig

    def rig(self, mesh: Mesh, skeleton: Skeleton | None = None) -> Rig:
        """`rig_file`'s rigging of a mesh in memory, for tests and benchmarks: `mesh` turned Y up,
        skinned to `skeleton` (in the input's frame), or to one the model generates. What the stages
        share is made once (`Prepared`: on a decimated proxy for a large mesh)."""
        mesh = self.upright(mesh)
        prepared = Prepared(mesh)
        return self.bind(mesh, self.skeleton(mesh, skeleton, prepared), prepared)

    def up_axis(self, source: Path | None = None) -> str:
        """The up setting for the input file `source` (None: a mesh in memory): `up`, or where it is
        None, "auto" for the inputs that carry no up axis, and Y for the formats that are Y up by
        definition or where no up-axis model is installed (the file's convention, as before one was)."""
        if self.up is not None:
            return self.up
        y_up = source is not None and source.name.lower().endswith(Y_UP_EXTENSIONS)
        return "y" if y_up or not up_path().is_file() else "auto"

    def upright(self, mesh: Mesh, source: Path | None = None) -> Mesh:
        """`mesh` (read from `source`) turned so that its up axis, as `up_axis` names it or the up
        scorer finds it, is +Y; where the scorer is unsure, the file's Y up is kept, unless a
        `template` is asked for and the mesh turned by the scorer's guess stands as a humanoid."""
        axis = self.up_axis(source)
        if axis == "auto":
            from rigcli.preprocess.up_scorer import detect_up

            guess, confidence = detect_up(self.up_scorer, mesh.vertices, mesh.faces, self.seed)
            axis = guess if confidence >= self.up_scorer.config.threshold else "y"
            # Asked for, the verdict is always told; by default only a turn is, the news among Y up files.
            level = logging.INFO if self.up == "auto" or axis != "y" else logging.DEBUG
            if axis == guess:
                log.log(level, "up axis: %s (confidence %.2f)", axis, confidence)
            elif self.template != "none" and self.stands_as_humanoid(mesh, guess):
                axis = guess
            else:
                log.log(level, "up axis: unsure (%s at %.2f), so the file's Y up is kept", guess, confidence)
        return mesh if axis == "y" else mesh.rotated(up_turn(axis))

    def stands_as_humanoid(self, mesh: Mesh, axis: str) -> bool:
        """Whether `mesh` turned `axis` up is taken for a humanoid, and for a likelier one than with
        the file's Y up: a body standing is a strong cue of which way is up."""
        turned = self.humanoid_likelihood(Prepared(mesh.rotated(up_turn(axis))))
        if turned < STANDING_HUMANOID:
            return False
        kept = self.humanoid_likelihood(Prepared(mesh))
        if turned > kept:
            log.info("up axis: %s, where the mesh stands as a humanoid (at %.2f; at %.2f with Y up)", axis, turned, kept)
        return turned > kept

    def humanoid_likelihood(self, prepared: Prepared, states: tuple | None = None) -> float:
        """How likely the landmark finder takes the prepared mesh for a humanoid, read at
        `template_turns` turns (from its `turned_states`, where they are made already)."""
        states = states or self.turned_states(prepared, self.template_turns)
        return self.landmark_finder.humanoid_over_turns(states[0])

    def skeleton(self, mesh: Mesh, given: Skeleton | None = None, prepared: Prepared | None = None) -> Skeleton:
        """The skeleton of `mesh` (turned by `upright`), in its frame, its joints named as `naming`
        asks: `given` (in the input's frame), once it is seen to fit the mesh, or else the
        `template` where it applies, or else one generated (from `prepared`, the mesh's, where it
        is made already)."""
        if given is not None:
            given = given.rotated(mesh.turn)
            check_overlap(mesh, given)
            return name_joints(given, self.naming)
        prepared = prepared or Prepared(mesh)
        with stage("skeleton"):
            turned = self.turned_states(prepared, self.template_turns) if self.template != "none" else None
            template = self.template_skeleton(prepared, turned) if turned is not None else None
            if template is not None:
                return template
            return name_joints(self.generated_skeleton(prepared, turned), self.naming)

    def bind(self, mesh: Mesh, skeleton: Skeleton, prepared: Prepared | None = None) -> Rig:
        """`mesh` bound to `skeleton` by the skinning weights (from `prepared`, the mesh's, where the
        skeleton used it already)."""
        prepared = prepared or Prepared(mesh)
        return Rig(mesh, skeleton, prepared.carry_back(self.weights(prepared, skeleton)))

    def weights(self, prepared: Prepared, skeleton: Skeleton) -> np.ndarray:
        """`(V,J)` skinning weights of the prepared mesh: the bone heat prior (rigcli.skinning.heat)
        as the shipped refiner corrects it (rigcli.skinning.refine), the prior alone where none is."""
        from rigcli.skinning.refine import shipped_refiner

        mesh = prepared.mesh
        # The skeleton's solid where it made one; else the prior makes its own, on a mesh of many parts only.
        solid = prepared.solids.get(heat.RESOLUTION)
        refiner = shipped_refiner()
        with stage("skinning"):
            if refiner is None:
                return skinning_prior(mesh.vertices, mesh.faces, skeleton, solid=solid)
            return refiner(mesh.vertices, mesh.faces, skeleton, solid=solid)

    def generated_skeleton(self, prepared: Prepared, turned: tuple | None = None) -> Skeleton:
        """The learned skeleton of the prepared mesh (from its `turned_states`, where they are made
        already), or with `generator` "geometric" its simplified curve skeleton (no model; see
        rigcli.skeleton.geometric), its joints numbered in `ordering`."""
        from rigcli.skeleton.geometric import RESOLUTION, geometric_skeleton

        if self.generator == "geometric":
            mesh = prepared.mesh
            return ordered(geometric_skeleton(mesh.vertices, mesh.faces, solid=prepared.solid(RESOLUTION)), self.ordering)
        # Imported here: rigging to a given skeleton, or to the curve skeleton, never needs the selector.
        from rigcli.skeleton.generate import at_own_turn, learned_skeleton

        states = at_own_turn(turned or self.turned_states(prepared, 1))
        cloud = prepared.points(self.joint_selector.config.points, self.seed)[0]
        return ordered(learned_skeleton(self.joint_selector, states, self.root_finder, cloud), self.ordering)

    def turned_states(self, prepared: Prepared, turns: int) -> tuple:
        """The prepared mesh's `turned_selector_states` at `turns` turns (rigcli.skeleton.generate):
        the learned skeleton reads the first, the mesh's own turn, and the template all of them."""
        from rigcli.skeleton.generate import turned_selector_states
        from rigcli.skeleton.geometric import RESOLUTION

        selector = self.joint_selector
        points = prepared.points(selector.config.points, self.seed)
        return turned_selector_states(prepared.mesh, selector, turns, self.seed, points, prepared.solid(RESOLUTION))

    def template_skeleton(self, prepared: Prepared, states: tuple) -> Skeleton | None:
        """Mixamo's skeleton of the prepared mesh, placed by the landmark finder from its
        `turned_states` and the points they were read from; with `template` "auto" only where the
        finder takes the mesh for a humanoid (else None)."""
        from rigcli.skeleton.template import placed_template

        finder = self.landmark_finder
        if self.template == "auto":
            likelihood = self.humanoid_likelihood(prepared, states)
            if likelihood < finder.config.threshold:
                log.info("template: none (a humanoid at %.2f only): the skeleton is generated", likelihood)
                return None
            log.info("template: mixamo (a humanoid at %.2f)", likelihood)
        cloud, _ = prepared.points(self.joint_selector.config.points, self.seed)
        return placed_template(prepared.mesh, self.joint_selector, finder, states, cloud)

    @cached_property
    def landmark_finder(self) -> LandmarkFinder:
        path = self.landmarks_checkpoint or landmarks_path()
        if not path.is_file():
            raise ModelMissing(f"no landmark model is installed ({path} is missing); use --template none")
        with stage("loading models"):
            from rigcli.skeleton.landmarks import load_landmark_finder

            finder = load_landmark_finder(path)
        if finder.config.selector != self.joint_selector.digest():
            raise RigcliError(f"{path} was trained on another joint selector than "
                              f"{self.selector_checkpoint or selector_path()}: use --template none")
        return finder

    @cached_property
    def joint_selector(self) -> Selector:
        path = self.selector_checkpoint or selector_path()
        if not path.is_file():
            raise ModelMissing(
                f"no skeleton model is installed ({path} is missing); use --generator geometric, "
                "or give a skeleton yourself (rig --skeleton RIG.txt, rig-batch --skeletons DIR)"
            )
        with stage("loading models"):
            from rigcli.skeleton.select import load_selector

            return load_selector(path)

    @cached_property
    def root_finder(self) -> RootFinder | None:
        """The shipped root finder, where it is installed and reads the selector in use; else none,
        and the skeleton keeps the curve skeleton's root."""
        if not root_path().is_file():
            return None
        with stage("loading models"):
            from rigcli.skeleton.root import load_root_finder

            finder = load_root_finder(root_path())
        if finder.config.selector != self.joint_selector.digest():
            log.warning("%s was trained on another joint selector than %s: the root stays the curve skeleton's",
                        root_path(), self.selector_checkpoint or selector_path())
            return None
        return finder

    @cached_property
    def up_scorer(self) -> UpScorer:
        if not up_path().is_file():
            raise ModelMissing(f"no up-axis model is installed ({up_path()} is missing); name the axis with --up")
        with stage("loading models"):
            from rigcli.preprocess.up_scorer import load_up_scorer

            return load_up_scorer(up_path())


def name_joints(skeleton: Skeleton, naming: str) -> Skeleton:
    """`skeleton` with its joints named as `naming` asks: Mixamo's names need a humanoid, and
    anything else keeps its names with a warning."""
    if naming == "generic":
        return skeleton
    names = mixamo_names(skeleton)
    if names is None:
        log.warning("--names mixamo: the skeleton is not a humanoid (Y up, facing +Z); its joint names are kept")
        return skeleton
    return Skeleton(skeleton.joints, skeleton.parents, names)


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
        log.warning(
            "%d of %d joints lie far outside the mesh: %s", len(far), len(skeleton),
            ", ".join(far[:10]) + (", ..." if len(far) > 10 else ""),
        )
