"""Build a training set: artist rigs (plus pose-augmented copies) and procedural ones, curated, in
Articulation-XL2.0 NPZ shards, so one loader serves it and the released data alike.

Sources: folders of OBJ + RigNet `_rig.txt` pairs, skinned GLB/glTF files and NPZ shards (read
non-recursively; a GLB beside a `_rig.txt` of its name is the same model and is read as the pair),
and `generate(seed)` models. FBX skins are not read (ufbx 0.0.5's bindings are only safe in the
child process `load_mesh` runs, which returns meshes): such files are listed as skipped. The test set (`.../data/rigged`) is refused.

The frame: every stored sample's `vertices`, `joints` and `pc_w_norm` are in ONE frame, the unit
cube `prepare_points` fits to the model's SDF remesh (the cube inference maps skeletons back
through). The released MagicArticulate code normalizes the points and the mesh with different
boxes, so its joints sit off its point clouds; here a trainer can use all three as they are.

Each artist rig yields itself and `poses` posed copies (`pose_rig`), named `UUID_poseK`; procedural
models are already varied and are not posed. Curation (`curate.py`) runs before the costly point
sampling; duplicates are found in job order, so the build is deterministic for any worker count.
A job that fails is recorded in `build_report.json` and the build goes on.
"""

from __future__ import annotations

import csv
import json
import multiprocessing
import re
import time
import traceback
import zlib
from collections import Counter
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np
import scipy.sparse
from rich.console import Console
from rich.progress import track

from rigcli.data.augment import pose_rig
from rigcli.data.curate import Curation, Rejected, clean_rig, fingerprint
from rigcli.data.synth.generate import generate
from rigcli.errors import RigcliError
from rigcli.io.atomic import atomic_output
from rigcli.io.gltf_rig import read_gltf_rig
from rigcli.io.mesh import load_mesh
from rigcli.io.npz import Sample, read_articulation_npz, write_articulation_npz
from rigcli.io.rignet import read_rignet
from rigcli.preprocess.sample import prepare_points
from rigcli.rig import Mesh, Rig
from rigcli.threads import environment, thread_variables

RIG_SUFFIX = "_rig.txt"
GLTF_SUFFIXES = (".glb", ".gltf")
UNREAD_SUFFIXES = {".fbx": "FBX skins are not read; convert the file to GLB (Blender, assimp)"}
MANIFEST = "MANIFEST.tsv"
REPORT = "build_report.json"
UNKNOWN = "unknown"


@dataclass(frozen=True)
class Source:
    """A rig as read, before curation; `real` ones (artist rigs) get pose-augmented copies."""

    uuid: str
    category: str
    rig: Rig
    real: bool


@dataclass(frozen=True)
class Job:
    """One unit of work: `load` (a picklable partial) reads or generates its sources."""

    name: str
    load: Callable[[], list[Source]]


@dataclass
class Outcome:
    """A source after curation and sampling: its samples, or the reason it was dropped."""

    uuid: str
    samples: list[Sample] = field(default_factory=list)
    fingerprint: tuple[tuple[int, int], np.ndarray] | None = None
    rejected: str | None = None
    renormalized: bool = False


@dataclass
class JobResult:
    outcomes: list[Outcome]
    failures: dict[str, str]


def build_dataset(
    out: Path,
    folders: list[Path],
    synth: int = 0,
    seed: int = 0,
    poses: int = 0,
    shard_size: int = 500,
    workers: int = 2,
    licences: frozenset[str] | None = None,
) -> dict:
    """Write the shards and `build_report.json` into `out`; returns the report. `licences` keeps
    only the folders' rigs under those licence families (`find_jobs`); procedural ones are rigcli's own."""
    start = time.perf_counter()
    jobs, skipped = [], {}
    for folder in folders:
        folder_jobs, folder_skipped = find_jobs(folder, licences)
        jobs += folder_jobs
        skipped.update(folder_skipped)
    jobs += [Job(f"synth:{seed + i}", partial(generated, seed + i)) for i in range(synth)]
    if not jobs:
        raise RigcliError("nothing to build: no rigs found and no --synth samples asked for")
    if any(out.glob("*.npz")):
        raise RigcliError(f"{out} already holds NPZ shards; build into an empty folder")
    out.mkdir(parents=True, exist_ok=True)

    curation, failures = Curation(), {}
    categories, rigs_kept, posed = Counter(), 0, 0
    shards = ShardWriter(out, shard_size)
    results = run_jobs(partial(run_job, poses=poses, seed=seed), jobs, workers)
    for result in track(results, total=len(jobs), description="building", console=Console(stderr=True)):
        failures.update(result.failures)
        for outcome in result.outcomes:
            if outcome.rejected is not None:
                curation.drop(outcome.uuid, outcome.rejected)
            elif curation.admit(outcome.uuid, outcome.fingerprint, outcome.renormalized):
                shards.add(outcome.samples)
                categories.update(s.category for s in outcome.samples)
                rigs_kept += 1
                posed += len(outcome.samples) - 1
    shards.close()

    report = {
        "jobs": len(jobs),
        "rigs_kept": rigs_kept,
        "samples": rigs_kept + posed,
        "posed_samples": posed,
        "shards": shards.count,
        "categories": dict(categories.most_common()),
        "dropped": curation.counts(),
        "dropped_names": curation.dropped,
        "renormalized": curation.renormalized,
        "failed": failures,
        "skipped": skipped,
        "settings": {"folders": [str(f.resolve()) for f in folders], "synth": synth, "seed": seed, "poses": poses,
                     "shard_size": shard_size, "workers": workers,
                     "licences": None if licences is None else sorted(licences)},
        "seconds": round(time.perf_counter() - start, 1),
    }
    with atomic_output(out / REPORT) as temporary:
        temporary.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    return report


# Sources.


def refuse_test_set(path: Path) -> None:
    """`RigcliError` if `path` is, or lies inside, a `data/rigged` test set (links resolved)."""
    resolved = path.resolve()
    for folder in (resolved, *resolved.parents):
        if folder.name == "rigged" and folder.parent.name == "data":
            raise RigcliError(f"{path} is in the test set {folder}: it must never be trained on")


def find_jobs(folder: Path, licences: frozenset[str] | None = None) -> tuple[list[Job], dict[str, str]]:
    """A job per rigged file of `folder`, and the files passed over with why. With `licences`
    (families, as `licence_family` names them), only the rigs whose MANIFEST.tsv licence is one of
    them: a rig the manifest does not name, or names no licence for, is passed over too."""
    refuse_test_set(folder)
    if not folder.is_dir():
        raise RigcliError(f"--from {folder} is not a folder")
    categories = read_manifest(folder / MANIFEST)
    families = {name: licence_family(text) for name, text in read_manifest(folder / MANIFEST, "license").items()}
    chosen = None if licences is None else frozenset(n for n, family in families.items() if family in licences)
    jobs, skipped = [], {}
    for path in sorted(folder.iterdir()):
        refuse_test_set(path)
        suffix = path.suffix.lower()
        name = path.name.removesuffix(RIG_SUFFIX) if path.name.endswith(RIG_SUFFIX) else path.stem
        if chosen is not None and suffix != ".npz" and name not in chosen and (
                path.name.endswith(RIG_SUFFIX) or suffix in GLTF_SUFFIXES):
            skipped[str(path)] = f"licence {families.get(name) or 'not stated'} is not among --licenses"
        elif path.name.endswith(RIG_SUFFIX):
            name = path.name.removesuffix(RIG_SUFFIX)
            mesh = path.with_name(f"{name}.obj")
            if mesh.is_file():
                jobs.append(Job(str(path), partial(artist_rig, mesh, path, categories.get(name, UNKNOWN))))
            else:
                skipped[str(path)] = f"no {mesh.name} beside it"
        elif suffix in GLTF_SUFFIXES and path.with_name(f"{path.stem}{RIG_SUFFIX}").exists():
            skipped[str(path)] = f"the model of {path.stem}{RIG_SUFFIX}, read from that"
        elif suffix in GLTF_SUFFIXES:
            jobs.append(Job(str(path), partial(gltf_rig, path, categories.get(path.stem, UNKNOWN))))
        elif suffix == ".npz":
            jobs.append(Job(str(path), partial(shard_rigs, path, categories, chosen)))
        elif suffix in UNREAD_SUFFIXES:
            skipped[str(path)] = UNREAD_SUFFIXES[suffix]
    return jobs, skipped


def read_manifest(path: Path, column: str = "category") -> dict[str, str]:
    """Model name -> `column` (`category`, `license`, ...) from a MANIFEST.tsv, if there is one."""
    if not path.is_file():
        return {}
    with open(path, newline="", encoding="utf-8") as file:
        return {row["name"]: row.get(column) or "" for row in csv.DictReader(file, delimiter="\t")}


def licence_family(licence: str) -> str | None:
    """The family of a MANIFEST `license` entry: its leading SPDX identifier less the version, in
    capitals ("CC-BY-SA-4.0 (nssm README)" -> "CC-BY-SA"), or None where it names none ("not stated")."""
    match = re.match(r"([A-Z][A-Za-z0-9]*(?:-[A-Z][A-Za-z]*)*)(?:-\d[\w.-]*)?(?=[\s;(]|$)", licence)
    return match.group(1).upper() if match else None


def artist_rig(mesh_path: Path, rig_path: Path, category: str) -> list[Source]:
    mesh = load_mesh(mesh_path)
    skeleton, weights = read_rignet(rig_path, len(mesh.vertices))
    if weights is None:
        raise RigcliError(f"{rig_path} has no skin lines")
    return [Source(mesh.name, category, Rig(mesh, skeleton, weights), real=True)]


def gltf_rig(path: Path, category: str) -> list[Source]:
    return [Source(path.stem, category, read_gltf_rig(path), real=True)]


def shard_rigs(path: Path, categories: dict[str, str], chosen: frozenset[str] | None = None) -> list[Source]:
    """The shard's rigs, only those named in `chosen` when it is given."""
    return [
        Source(s.uuid, s.category or categories.get(s.uuid, UNKNOWN), s.rig, real=True)
        for s in read_articulation_npz(path) if chosen is None or s.uuid in chosen
    ]


def generated(seed: int) -> list[Source]:
    sample = generate(seed)
    return [Source(sample.rig.mesh.name, sample.category, sample.rig, real=False)]


# Work, in the worker processes.


def run_job(job: Job, poses: int, seed: int) -> JobResult:
    """Load a job's sources, curate each, and make its samples; failures are recorded, not raised."""
    try:
        sources = job.load()
    except Exception as error:  # a corrupt file may raise anything; the build goes on
        return JobResult([], {job.name: describe(error)})
    outcomes, failures = [], {}
    for source in sources:
        try:
            outcomes.append(curated_samples(source, poses, seed))
        except Exception as error:
            failures[source.uuid] = describe(error)
    return JobResult(outcomes, failures)


def curated_samples(source: Source, poses: int, seed: int) -> Outcome:
    """The source and its posed copies as unit-cube samples, unless curation drops it."""
    try:
        rig, renormalized = clean_rig(source.rig)
    except Rejected as rejected:
        return Outcome(source.uuid, rejected=rejected.reason)
    # Seeded by name, so a rig gets the same poses whatever the job order or worker count.
    rng = np.random.default_rng([seed, zlib.crc32(source.uuid.encode())])
    rigs = {source.uuid: rig}
    for k in range(poses if source.real else 0):
        rigs[f"{source.uuid}_pose{k + 1}"] = pose_rig(rig, rng)
    samples = [unit_cube_sample(r, uuid, source.category) for uuid, r in rigs.items()]
    return Outcome(source.uuid, samples, fingerprint(rig), renormalized=renormalized)


def unit_cube_sample(rig: Rig, uuid: str, category: str) -> Sample:
    """The rig moved into the unit cube of its point cloud, with that point cloud: one frame for all."""
    points, cube = prepare_points(rig.mesh.vertices, rig.mesh.faces)
    mesh = Mesh.from_arrays(cube.apply(rig.mesh.vertices), rig.mesh.faces, name=uuid)
    weights = scipy.sparse.csr_matrix(rig.weights)
    return Sample(Rig(mesh, cube.apply_skeleton(rig.skeleton), weights), points.astype(np.float32), uuid, category)


def describe(error: Exception) -> str:
    return "".join(traceback.format_exception_only(error)).strip()


def run_jobs(work: Callable[[Job], JobResult], jobs: list[Job], workers: int) -> Iterator[JobResult]:
    """`work` over the jobs, results in job order: in this process, or in `workers` processes."""
    if workers <= 1:
        yield from map(work, jobs)
        return
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        # Spawned workers inherit the environment when `map` submits the jobs and starts them; one
        # thread each keeps W workers to W cores.
        with environment(thread_variables()):
            results = pool.map(work, jobs)
        yield from results


class ShardWriter:
    """Collects samples and writes each `size` of them as `shard_NNNNN.npz` in `folder`."""

    def __init__(self, folder: Path, size: int) -> None:
        self.folder, self.size, self.count = folder, size, 0
        self.pending: list[Sample] = []

    def add(self, samples: list[Sample]) -> None:
        self.pending += samples
        while len(self.pending) >= self.size:
            self.write(self.pending[: self.size])
            self.pending = self.pending[self.size :]

    def close(self) -> None:
        if self.pending:
            self.write(self.pending)
            self.pending = []

    def write(self, samples: list[Sample]) -> None:
        write_articulation_npz(self.folder / f"shard_{self.count:05d}.npz", samples)
        self.count += 1
