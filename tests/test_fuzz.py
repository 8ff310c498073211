"""The readers on hundreds of damaged files: each ends in a valid result or one clean error line, in seconds.

The files are the shipped example (the mannequin and its skeleton) in every input format, written with
rigcli's own writers and trimesh, then truncated, bit-flipped, given huge counts, NaNs and stray tokens.
A fixed seed makes every run try the same files.
"""

from __future__ import annotations

import contextlib
import re
import resource
import signal
import struct
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import trimesh

from rigcli.cli.common import run
from rigcli.cli.rig import command as rig_command
from rigcli.errors import RigcliError
from rigcli.export.formats import write_rig
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.rig import Mesh, Rig, Skeleton

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
MANNEQUIN = EXAMPLES / "mannequin.obj"
MANNEQUIN_RIG = EXAMPLES / "mannequin_rig.txt"
CASE_SECONDS = 10
# Cases per seed file: the FBX reader starts a process per file, so it gets fewer.
CASES = {"small.obj": 90, "mannequin.obj": 10, "mannequin_rig.txt": 60, "skinned_rig.txt": 60, "binary.ply": 40,
         "ascii.ply": 20, "binary.stl": 40, "ascii.stl": 20, "model.glb": 70, "model.gltf": 60, "model.fbx": 30}
TOKENS = [b"nan", b"inf", b"-inf", b"1e308", b"-1", b"0", b"99999999999", b"4294967296", b"x", b"\xff\xfe", b"",
          b"//", b"1/2/3/4", b"joints", b"f", b"{", b'"', b"null", b"[]"]
HUGE = [0xFFFFFFFF, 0x7FFFFFFF, 0x10000000, 0x80000000]


def seeds(folder: Path) -> dict[str, bytes]:
    """The example in every format: a quarter of the mannequin (fast to read) and the whole OBJ and skeleton."""
    mannequin = trimesh.load(MANNEQUIN, process=False)
    keep = np.flatnonzero((mannequin.faces < len(mannequin.vertices) // 4).all(axis=1))
    small = trimesh.Trimesh(mannequin.vertices, mannequin.faces[keep], process=False)
    small.remove_unreferenced_vertices()
    files = {"small.obj": small.export(file_type="obj").encode(),
             "mannequin.obj": MANNEQUIN.read_bytes(), "mannequin_rig.txt": MANNEQUIN_RIG.read_bytes(),
             "binary.ply": small.export(file_type="ply"), "ascii.ply": small.export(file_type="ply", encoding="ascii"),
             "binary.stl": small.export(file_type="stl"), "ascii.stl": small.export(file_type="stl_ascii").encode()}
    mesh = Mesh.from_arrays(small.vertices, small.faces, name="small")
    low, high = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    weights = np.stack([np.linspace(0, 1, len(mesh.vertices)), np.linspace(1, 0, len(mesh.vertices))], axis=1)
    rig = Rig(mesh, Skeleton(np.array([low, high]), np.array([-1, 0]), ("root", "tip")), weights)
    for name in ("model.glb", "model.gltf", "model.fbx", "skinned_rig.txt"):
        write_rig(folder / name, rig)
        files[name] = (folder / name).read_bytes()
    return files


def truncated(data: bytes, rng: np.random.Generator) -> bytes:
    return data[: int(rng.integers(0, len(data)))]


def flipped(data: bytes, rng: np.random.Generator) -> bytes:
    out = bytearray(data)
    for at in rng.integers(0, len(out), int(rng.integers(1, 12))):
        out[at] ^= int(rng.integers(1, 256))
    return bytes(out)


def inserted(data: bytes, rng: np.random.Generator) -> bytes:
    at = int(rng.integers(0, len(data)))
    return data[:at] + rng.bytes(int(rng.integers(1, 64))) + data[at:]


def huge_word(data: bytes, rng: np.random.Generator) -> bytes:
    """A 32-bit count (or offset, or length) made huge, most often in the header."""
    out = bytearray(data)
    end = 128 if rng.random() < 0.6 else len(out) - 4
    at = int(rng.integers(0, max(1, end)))
    out[at: at + 4] = struct.pack("<I", HUGE[int(rng.integers(len(HUGE)))])
    return bytes(out)


def nans(data: bytes, rng: np.random.Generator) -> bytes:
    """NaN and infinite floats written over the data (vertex coordinates, matrices, weights)."""
    out = bytearray(data)
    for at in rng.integers(len(out) // 8, len(out) - 4, int(rng.integers(1, 20))):
        at -= at % 4
        out[at: at + 4] = struct.pack("<f", [np.nan, np.inf, -np.inf][int(rng.integers(3))])
    return bytes(out)


def tokens(data: bytes, rng: np.random.Generator) -> bytes:
    """Words of a text file replaced with NaNs, huge numbers, zero indices and stray symbols."""
    words = list(re.finditer(rb"[^\s,:\[\]{}]+", data))
    out = data
    for match in sorted((words[int(i)] for i in rng.integers(0, len(words), int(rng.integers(1, 5)))),
                        key=lambda match: -match.start()):
        out = out[: match.start()] + TOKENS[int(rng.integers(len(TOKENS)))] + out[match.end():]
    return out


def lines(data: bytes, rng: np.random.Generator) -> bytes:
    """A line dropped, repeated or moved."""
    rows = data.split(b"\n")
    at, to = (int(i) for i in rng.integers(0, len(rows), 2))
    kind = int(rng.integers(3))
    if kind == 0:
        del rows[at]
    elif kind == 1:
        rows.insert(to, rows[at])
    else:
        rows[at], rows[to] = rows[to], rows[at]
    return b"\n".join(rows)


def huge_count(data: bytes, rng: np.random.Generator) -> bytes:
    """The file's own count fields set huge: PLY elements, the STL triangle count, glTF accessor counts."""
    number = str(HUGE[int(rng.integers(len(HUGE)))]).encode()
    if data.startswith(b"ply"):
        return re.sub(rb"(element \w+ )\d+", lambda m: m.group(1) + number, data, count=int(rng.integers(1, 3)))
    if data.startswith(b"glTF") or data.lstrip().startswith(b"{"):
        return re.sub(rb'("(?:count|byteLength|byteOffset|bufferView)":\s*)\d+', lambda m: m.group(1) + number,
                      data, count=int(rng.integers(1, 4)))
    if len(data) > 84 and not data.startswith(b"solid"):
        return data[:80] + struct.pack("<I", HUGE[int(rng.integers(len(HUGE)))]) + data[84:]
    return huge_word(data, rng)


TEXT = (truncated, flipped, inserted, tokens, tokens, lines, huge_count)
BINARY = (truncated, flipped, inserted, huge_word, nans, huge_count, huge_count)


def mutations(files: dict[str, bytes]) -> Iterator[tuple[str, bytes]]:
    rng = np.random.default_rng(31)
    for name, count in CASES.items():
        data = files[name]
        text = name.endswith((".obj", ".txt", ".gltf")) or name.startswith("ascii")
        for number in range(count):
            mutate = (TEXT if text else BINARY)[int(rng.integers(len(TEXT)))]
            yield f"{number:03d}_{mutate.__name__}_{name}", mutate(data, rng)


class CaseTimeout(Exception):
    pass


@contextlib.contextmanager
def time_limit(seconds: int) -> Iterator[None]:
    def expire(signum: int, frame: object) -> None:
        raise CaseTimeout(f"still reading after {seconds} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


@contextlib.contextmanager
def memory_limit(extra: int) -> Iterator[None]:
    """At most `extra` more bytes of address space, so a huge count fails here instead of swapping the machine."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    in_use = int(Path("/proc/self/statm").read_text().split()[0]) * resource.getpagesize()
    resource.setrlimit(resource.RLIMIT_AS, (in_use + extra, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def reader(path: Path) -> Callable[[], object]:
    return (lambda: read_rignet(path)) if path.name.endswith("_rig.txt") else (lambda: load_mesh(path))


@pytest.mark.slow
def test_damaged_files_give_a_result_or_one_clean_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    files = seeds(tmp_path)
    cases, kept = tmp_path / "cases", tmp_path / "refused"
    cases.mkdir()
    kept.mkdir()
    problems, refused = [], []
    with memory_limit(3 << 30):
        for name, data in mutations(files):
            path = cases / name
            path.write_bytes(data)
            try:
                with time_limit(CASE_SECONDS):
                    reader(path)()
            except RigcliError as error:
                if not str(error).strip() or str(error).endswith("()"):
                    problems.append(f"{name}: an error that gives no reason: {error!r}")
                refused.append(path.rename(kept / name))
            except Exception as error:  # what the test is for: any other exception is a reader defect
                problems.append(f"{name}: {type(error).__name__}: {error}")
            path.unlink(missing_ok=True)
            if any(cases.iterdir()):
                problems.append(f"{name}: reading it left {sorted(p.name for p in cases.iterdir())}")
    assert sum(CASES.values()) >= 500
    assert not problems, "\n".join(problems)
    assert len(refused) > sum(CASES.values()) // 4  # the mutations do damage

    # Through the command line, refused files are one line, exit 1 and no output.
    for path in refused[::len(refused) // 8][:8]:
        output = tmp_path / "rigged.glb"
        mesh, skeleton = (MANNEQUIN, path) if path.name.endswith("_rig.txt") else (path, MANNEQUIN_RIG)
        with pytest.raises(SystemExit) as exit:
            run(rig_command, [str(mesh), "--skeleton", str(skeleton), "-o", str(output)])
        error = capsys.readouterr().err
        assert exit.value.code == 1 and len(error.strip().splitlines()) == 1, (path.name, error)
        assert not output.exists()
