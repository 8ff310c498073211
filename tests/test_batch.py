"""`rig-batch` as a user meets it: bad files reported and passed over, hung and killed workers
replaced, interrupted batches resumed, whole outputs or none, and the same on Ray.

The models are skinned to the example's own skeleton (`--skeletons`), so each takes seconds. A
named pipe stands in for a file that hangs its reader (as on a stalled network mount): opening it
blocks until someone writes, and only a glTF reader opens it (trimesh refuses non-regular files).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pygltflib
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
MANNEQUIN = EXAMPLES / "mannequin.obj"
MANNEQUIN_RIG = EXAMPLES / "mannequin_rig.txt"
ROOT = Path(__file__).resolve().parents[1]

BROKEN = {
    "empty.obj": ("", "no vertices"),
    "text.obj": ("this is not a mesh\n" * 20, "no vertices"),
    "nan.obj": ("v 0 0 0\nv 1 0 0\nv nan 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 2 4\n", "nan"),
    "triangle.obj": ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "flat"),
}


def command(*args: str | Path) -> list[str]:
    return [sys.executable, "-m", "rigcli.cli.batch", *map(str, args)]


def rig_batch(*args: str | Path, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(command(*args), capture_output=True, text=True, timeout=180, cwd=cwd)


def models(root: Path, names: list[str]) -> tuple[Path, Path]:
    """A folder with the example mannequin at each name, and the folder of their skeletons."""
    inputs, skeletons = root / "in", root / "skeletons"
    for name in names:
        for path, source in ((inputs / name, MANNEQUIN), (skeletons / f"{Path(name).with_suffix('')}_rig.txt", MANNEQUIN_RIG)):
            path.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(source, path)
    return inputs, skeletons


def given(skeletons: Path) -> tuple[str | Path, ...]:
    """The options that rig to the given skeletons with the prior: no model, seconds per file."""
    return "--skeletons", skeletons


def statuses(report: Path, inputs: Path) -> dict[str, dict]:
    """The report's entries by input name relative to the input folder."""
    files = json.loads(report.read_text())["files"]
    return {Path(entry["input"]).relative_to(inputs).as_posix(): entry for entry in files}


def tree(folder: Path) -> set[str]:
    return {path.relative_to(folder).as_posix() for path in folder.rglob("*") if path.is_file()}


def fingerprint(folder: Path) -> dict[str, tuple[int, int]]:
    """Inode and modification time of every file: an atomic rewrite changes both."""
    return {name: ((folder / name).stat().st_ino, (folder / name).stat().st_mtime_ns) for name in tree(folder)}


def open_when_read(fifo: Path, timeout: float = 120) -> int:
    """A write end of `fifo`, opened as soon as a reader has it open (then the reader blocks on it)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
        except OSError as error:
            if error.errno != errno.ENXIO or time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def reader_pid(fifo: Path, timeout: float = 30) -> int:
    """The process (other than this one) that has `fifo` open."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for fd in Path("/proc").glob("[0-9]*/fd/*"):
            with contextlib.suppress(OSError):  # a file or process that just went away
                if os.readlink(fd) == str(fifo) and int(fd.parent.parent.name) != os.getpid():
                    return int(fd.parent.parent.name)
        time.sleep(0.1)
    raise AssertionError(f"nobody reads {fifo}")


def assert_no_reader(fifo: Path) -> None:
    with pytest.raises(OSError) as raised:
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
    assert raised.value.errno == errno.ENXIO, "a worker still reads the pipe"


@pytest.mark.slow
def test_broken_files_are_reported_and_finished_files_are_not_redone(tmp_path: Path) -> None:
    inputs, skeletons = models(tmp_path, ["models/mannequin.obj", "models/deep/mannequin.obj"])
    for name, (text, _) in BROKEN.items():
        (inputs / name).write_text(text)
    (inputs / "models" / "mannequin.stl").write_text("")  # would write the same mannequin.glb
    os.mkfifo(inputs / "hang.glb")
    out, report = tmp_path / "out", tmp_path / "report.json"
    args = (inputs, "-o", out, "--recursive", *given(skeletons), "--workers", 2, "--timeout", 12,
            "--format", "glb,fbx,rignet", "--report", report)

    result = rig_batch(*args)
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr
    good = {f"models/{folder}mannequin{suffix}" for folder in ("", "deep/") for suffix in (".glb", ".fbx", "_rig.txt")}
    assert tree(out) == good  # nothing of the broken files, no temporary files
    assert len(pygltflib.GLTF2().load(str(out / "models" / "deep" / "mannequin.glb")).skins) == 1
    entries = statuses(report, inputs)
    for name in ("models/mannequin.obj", "models/deep/mannequin.obj"):
        assert entries[name]["status"] == "ok"
        assert (entries[name]["joints"], entries[name]["bones"]) == (22, 21)
        assert {Path(p).relative_to(out).as_posix() for p in entries[name]["outputs"]} <= good
    for name, (_, reason) in BROKEN.items():
        assert entries[name]["status"] == "failed"
        assert reason in entries[name]["error"].lower(), entries[name]
        assert name in result.stderr
    assert entries["models/mannequin.stl"]["status"] == "failed"
    assert "mannequin.obj makes the same mannequin.glb" in entries["models/mannequin.stl"]["error"]
    assert entries["hang.glb"]["status"] == "timeout"
    assert "timeout" in entries["hang.glb"]["error"]
    assert "timeout" in result.stdout and "failed" in result.stdout  # the summary table

    # A rerun redoes the failures only: the finished outputs are neither rewritten nor touched.
    (inputs / "hang.glb").unlink()
    before = fingerprint(out)
    rerun = rig_batch(*args, "--skip-existing")
    assert rerun.returncode == 1, rerun.stderr
    entries = statuses(report, inputs)
    assert entries["models/mannequin.obj"]["status"] == entries["models/deep/mannequin.obj"]["status"] == "skipped"
    assert all(entries[name]["status"] == "failed" for name in BROKEN)
    assert fingerprint(out) == before

    for name in [*BROKEN, "models/mannequin.stl"]:
        (inputs / name).unlink()
    done = rig_batch(*args, "--skip-existing")
    assert done.returncode == 0, done.stderr
    assert {entry["status"] for entry in statuses(report, inputs).values()} == {"skipped"}
    assert fingerprint(out) == before


@pytest.mark.slow
def test_a_killed_worker_is_recorded_and_the_next_run_finishes(tmp_path: Path) -> None:
    inputs, skeletons = models(tmp_path, ["a.obj"])
    shutil.copy(MANNEQUIN_RIG, skeletons / "hang_rig.txt")
    os.mkfifo(inputs / "hang.glb")
    out, report = tmp_path / "out", tmp_path / "report.json"
    out.mkdir()
    # What a writer killed mid-file leaves behind: neither counts as done, both are removed.
    (out / ".a.glb.k1ll3d.tmp").write_bytes(b"glTF half")
    (out / ".hang.glb.k1ll3d.tmp").write_bytes(b"glTF half")
    args = (inputs, "-o", out, *given(skeletons), "--workers", 2, "--report", report, "--skip-existing")

    batch = subprocess.Popen(command(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    pipe = open_when_read(inputs / "hang.glb")
    try:
        os.kill(reader_pid(inputs / "hang.glb"), signal.SIGKILL)
        stdout, stderr = batch.communicate(timeout=300)
    finally:
        os.close(pipe)
    assert batch.returncode == 1, stderr
    assert "Traceback" not in stderr
    entries = statuses(report, inputs)
    assert entries["a.obj"]["status"] == "ok"
    assert entries["hang.glb"]["status"] == "failed"
    assert "died" in entries["hang.glb"]["error"] and "SIGKILL" in entries["hang.glb"]["error"]
    assert tree(out) == {"a.glb"}

    # The next run rigs the file that failed (now a real model: the rigged mannequin) and skips the other.
    (inputs / "hang.glb").unlink()
    shutil.copy(out / "a.glb", inputs / "hang.glb")
    before = fingerprint(out)
    rerun = rig_batch(*args)
    assert rerun.returncode == 0, rerun.stderr
    entries = statuses(report, inputs)
    assert (entries["a.obj"]["status"], entries["hang.glb"]["status"]) == ("skipped", "ok")
    assert any("skin" in warning for warning in entries["hang.glb"]["warnings"])  # a worker's log comes back
    assert tree(out) == {"a.glb", "hang.glb"}
    assert fingerprint(out)["a.glb"] == before["a.glb"]


@pytest.mark.slow
@pytest.mark.parametrize("signal_number", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_batch_leaves_no_partial_output_and_resumes(tmp_path: Path, signal_number: int) -> None:
    inputs, skeletons = models(tmp_path, ["a.obj"])
    shutil.copy(MANNEQUIN_RIG, skeletons / "z_rig.txt")
    os.mkfifo(inputs / "z.glb")
    out, report = tmp_path / "out", tmp_path / "report.json"
    args = (inputs, "-o", out, *given(skeletons), "--workers", 1, "--report", report, "--skip-existing")

    # Its own session, so that the signal goes to its process group as Ctrl-C on a terminal sends it;
    # SIGINT handled here, so the batch starts with it at its default even when this test run was
    # started where SIGINT is ignored (a shell's background job), which a child would inherit.
    handler = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        batch = subprocess.Popen(command(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                 start_new_session=True)
    finally:
        signal.signal(signal.SIGINT, handler)
    pipe = open_when_read(inputs / "z.glb")  # the one worker is on z.glb, so a.obj is done
    try:
        os.killpg(batch.pid, signal_number)
        stdout, stderr = batch.communicate(timeout=120)
    finally:
        os.close(pipe)
    assert batch.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    assert_no_reader(inputs / "z.glb")  # its worker was stopped with it
    assert tree(out) == {"a.glb"}
    assert statuses(report, inputs)["a.obj"]["status"] == "ok"

    (inputs / "z.glb").unlink()
    shutil.copy(out / "a.glb", inputs / "z.glb")
    rerun = rig_batch(*args)
    assert rerun.returncode == 0, rerun.stderr
    entries = statuses(report, inputs)
    assert (entries["a.obj"]["status"], entries["z.glb"]["status"]) == ("skipped", "ok")
    assert tree(out) == {"a.glb", "z.glb"}


@pytest.mark.slow
def test_a_missing_model_exits_2_before_any_work(tmp_path: Path) -> None:
    # A checkout whose weights/ folder is empty: the package copied beside one, run from there.
    checkout = tmp_path / "checkout"
    shutil.copytree(ROOT / "rigcli", checkout / "rigcli", ignore=shutil.ignore_patterns("__pycache__"))
    (checkout / "weights").mkdir()
    inputs, _ = models(tmp_path, ["a.obj"])
    result = rig_batch(inputs, "-o", tmp_path / "out", cwd=checkout)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "no skeleton model" in lines[0] and str(checkout) in lines[0], result.stderr
    assert not tree(tmp_path / "out")


@pytest.mark.parametrize(
    "case, code, words",
    [
        ("missing folder", 1, "does not exist"),
        ("no meshes", 1, "--recursive"),
        ("unknown format", 2, "choose from"),
        ("output is input", 1, "must not be the input"),
        ("skeletons and template", 2, "--template"),
    ],
)
@pytest.mark.slow
def test_bad_arguments_are_one_line(tmp_path: Path, case: str, code: int, words: str) -> None:
    inputs, _ = models(tmp_path, ["sub/a.obj"])
    args = {
        "missing folder": (tmp_path / "nowhere", "-o", tmp_path / "out"),
        "no meshes": (inputs, "-o", tmp_path / "out"),
        "unknown format": (inputs, "-o", tmp_path / "out", "--format", "glb,usdz"),
        "output is input": (inputs, "-o", inputs, "--recursive"),
        "skeletons and template": (inputs, "-o", tmp_path / "out", "--skeletons", inputs, "--template", "mixamo"),
    }[case]
    result = rig_batch(*args)
    assert result.returncode == code, result.stderr
    assert "Traceback" not in result.stderr
    assert words in result.stderr, result.stderr
    assert not (tmp_path / "out").exists() or not tree(tmp_path / "out")


@pytest.mark.slow
def test_ray_gives_the_same_outputs_as_local_processes(tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    inputs, skeletons = models(tmp_path, ["a.obj", "sub/b.obj"])
    (inputs / "nan.obj").write_text(BROKEN["nan.obj"][0])
    common = ("--recursive", *given(skeletons), "--workers", 2)

    local = rig_batch(inputs, "-o", tmp_path / "local", *common, "--report", tmp_path / "local.json")
    ray.init(num_cpus=2, include_dashboard=False, object_store_memory=100 * 2**20, log_to_driver=False)
    try:
        address = ray.get_runtime_context().gcs_address
        remote = rig_batch(inputs, "-o", tmp_path / "ray", *common, "--ray", address, "--report", tmp_path / "ray.json")
    finally:
        ray.shutdown()
    assert local.returncode == remote.returncode == 1, remote.stderr
    assert tree(tmp_path / "local") == tree(tmp_path / "ray") == {"a.glb", "sub/b.glb"}
    for name in tree(tmp_path / "local"):
        assert (tmp_path / "local" / name).read_bytes() == (tmp_path / "ray" / name).read_bytes(), name

    def outcome(entry: dict) -> tuple:
        return entry["status"], entry["joints"], entry["bones"], entry["error"], len(entry["outputs"])

    local_entries, ray_entries = statuses(tmp_path / "local.json", inputs), statuses(tmp_path / "ray.json", inputs)
    assert {k: outcome(v) for k, v in local_entries.items()} == {k: outcome(v) for k, v in ray_entries.items()}
    assert ray_entries["nan.obj"]["status"] == "failed"



@pytest.mark.slow
def test_workers_die_with_a_killed_batch(tmp_path: Path) -> None:
    inputs, skeletons = models(tmp_path, ["a.obj"])
    shutil.copy(MANNEQUIN_RIG, skeletons / "hang_rig.txt")
    (inputs / "a.obj").unlink()
    os.mkfifo(inputs / "hang.glb")
    out = tmp_path / "out"
    batch = subprocess.Popen(command(inputs, "-o", out, *given(skeletons)), stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    pipe = open_when_read(inputs / "hang.glb")  # its one worker now reads the pipe
    try:
        batch.kill()  # kill -9 on the batch alone: it cannot stop its workers itself
        batch.wait(timeout=60)
        deadline = time.monotonic() + 10
        while True:
            try:
                assert_no_reader(inputs / "hang.glb")
                break
            except pytest.fail.Exception:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
    finally:
        os.close(pipe)
    assert tree(out) == set()
