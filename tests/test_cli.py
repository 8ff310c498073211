"""The `rig` command as a user meets it: one clear line for every mistake, whole outputs or none."""

from __future__ import annotations

import hashlib
import os
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np
import pygltflib
import pytest
import trimesh
from PIL import Image

from conftest import RIGGED, assert_rigcheck_passes, requires_rigcheck, requires_shared
import rigcli.models
from rigcli.cli.common import run
from rigcli.cli.rig import command as rig_command
from rigcli.eval.skeleton import skeleton_metrics
from rigcli.io.gltf_rig import read_gltf_rig
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.preprocess.normalize import UnitCube

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
MANNEQUIN = EXAMPLES / "mannequin.obj"
MANNEQUIN_RIG = EXAMPLES / "mannequin_rig.txt"


def rig(*args: str | Path, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rigcli.cli.rig", *map(str, args)],
        capture_output=True, text=True, cwd=cwd, timeout=300,
    )


def assert_one_line_error(result: subprocess.CompletedProcess, *words: str) -> None:
    assert result.returncode == 1, result.stderr
    lines = [line for line in result.stderr.splitlines() if "error" in line]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    for word in words:
        assert word.lower() in lines[0].lower(), lines[0]


@pytest.mark.slow
def test_example_rigs_into_a_valid_glb(tmp_path: Path) -> None:
    output = tmp_path / "mannequin.glb"
    result = rig(MANNEQUIN, "--skeleton", MANNEQUIN_RIG, "-o", output)
    assert result.returncode == 0, result.stderr
    gltf = pygltflib.GLTF2().load(str(output))
    assert len(gltf.skins) == 1
    assert [n.name for n in gltf.nodes if n.name].count("left_elbow") == 1
    assert list(tmp_path.iterdir()) == [output]


@pytest.mark.slow
@requires_rigcheck
def test_example_passes_rigcheck(tmp_path: Path) -> None:
    output = tmp_path / "mannequin.glb"
    assert rig(MANNEQUIN, "--skeleton", MANNEQUIN_RIG, "-o", output).returncode == 0
    assert_rigcheck_passes(output, tmp_path / "report")


@pytest.mark.slow
@pytest.mark.parametrize("ordering", ["spatial", "hier"])
def test_without_a_skeleton_the_shipped_model_makes_one(tmp_path: Path, ordering: str) -> None:
    result = rig(MANNEQUIN, "-o", tmp_path / "out.glb", "--skeleton-only", tmp_path / "out_rig.txt",
                 "--ordering", ordering)
    assert result.returncode == 0, result.stderr
    skeleton = read_rignet(tmp_path / "out_rig.txt")[0]
    # The bound lies below the geometric baseline's score against the mannequin's own joints, so
    # only a learned skeleton passes, in either ordering (the orderings only renumber the joints).
    truth = read_rignet(MANNEQUIN_RIG)[0]
    score = skeleton_metrics(skeleton, truth, UnitCube.fit(load_mesh(MANNEQUIN).vertices))
    assert score["cd_j2j"] < 2.8
    assert 15 <= len(skeleton) <= 33
    rig_back = read_gltf_rig(tmp_path / "out.glb")
    np.testing.assert_allclose(rig_back.skeleton.joints, skeleton.joints, atol=1e-5)


@pytest.mark.slow
def test_geometric_generator_needs_no_model(tmp_path: Path) -> None:
    result = rig(MANNEQUIN, "--generator", "geometric", "-o", tmp_path / "out.glb",
                 "--skeleton-only", tmp_path / "out_rig.txt")
    assert result.returncode == 0, result.stderr
    generated = read_rignet(tmp_path / "out_rig.txt")[0]
    truth = read_rignet(MANNEQUIN_RIG)[0]
    assert len(generated) >= 10
    # The typical true joint has a generated one nearby (median within 10% of the mannequin's height).
    height = np.ptp(truth.joints[:, 1])
    nearest = np.linalg.norm(truth.joints[:, None] - generated.joints[None], axis=-1).min(axis=1)
    assert np.median(nearest) < 0.1 * height


def test_a_missing_model_is_one_line_and_exit_2(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                 capsys: pytest.CaptureFixture) -> None:
    monkeypatch.setattr(rigcli.models, "models_folder", lambda: tmp_path / "nowhere")
    with pytest.raises(SystemExit) as exit:
        run(rig_command, [str(MANNEQUIN), "-o", str(tmp_path / "out.glb")])
    assert exit.value.code == 2
    error = capsys.readouterr().err
    assert "no skeleton model" in error and len(error.strip().splitlines()) == 1
    assert not (tmp_path / "out.glb").exists()


def write(path: Path, text: str | bytes) -> Path:
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


BAD_INPUTS = {
    "missing": (None, "does not exist"),
    "empty.obj": ("", "empty"),
    "text.obj": ("this is not a mesh\n" * 20, ""),
    "nan.obj": ("v 0 0 0\nv 1 0 0\nv nan 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 2 4\n", "nan"),
    "points.ply": (None, "point cloud"),
    "triangle.obj": ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "flat"),
    "mesh.xyz": ("0 0 0\n", "supported"),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(BAD_INPUTS))
def test_bad_input_is_one_line_and_no_output(tmp_path: Path, name: str) -> None:
    text, word = BAD_INPUTS[name]
    source = tmp_path / name
    if name == "points.ply":
        trimesh.PointCloud(np.random.default_rng(0).random((100, 3))).export(source)
    elif text is not None:
        write(source, text)
    before = hashlib.sha256(source.read_bytes()).hexdigest() if source.exists() else None
    out = tmp_path / "out" / "rigged.glb"
    out.parent.mkdir()
    result = rig(source, "--skeleton", MANNEQUIN_RIG, "-o", out)
    assert_one_line_error(result, word)
    assert not any(out.parent.iterdir())
    if before is not None:
        assert hashlib.sha256(source.read_bytes()).hexdigest() == before


def test_malformed_rig_file(tmp_path: Path) -> None:
    bad = write(tmp_path / "bad_rig.txt", "joints a 0 0 0\njoints b 0 1\nroot a\n")
    assert_one_line_error(rig(MANNEQUIN, "--skeleton", bad, "-o", tmp_path / "o.glb"), "bad_rig.txt")
    cyclic = write(tmp_path / "cyclic_rig.txt",
                   "joints a 0 0 0\njoints b 0 1 0\njoints c 0 2 0\nroot a\nhier b c\nhier c b\n")
    assert_one_line_error(rig(MANNEQUIN, "--skeleton", cyclic, "-o", tmp_path / "o.glb"), "cyclic_rig.txt")
    assert not list(tmp_path.glob("*.glb"))


def test_skeleton_in_other_units_is_refused(tmp_path: Path) -> None:
    text = MANNEQUIN_RIG.read_text().splitlines()
    scaled = []
    for line in text:
        words = line.split()
        if words[0] == "joints":
            words[2:5] = [str(float(w) * 100) for w in words[2:5]]
        scaled.append(" ".join(words))
    centimetres = write(tmp_path / "cm_rig.txt", "\n".join(scaled) + "\n")
    assert_one_line_error(rig(MANNEQUIN, "--skeleton", centimetres, "-o", tmp_path / "o.glb"), "units")


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write into read-only folders")
def test_read_only_output_folder(tmp_path: Path) -> None:
    folder = tmp_path / "locked"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        assert_one_line_error(rig(MANNEQUIN, "--skeleton", MANNEQUIN_RIG, "-o", folder / "o.glb"), "writable")
    finally:
        folder.chmod(0o755)


def test_missing_output_folder_and_bad_suffix(tmp_path: Path) -> None:
    assert_one_line_error(rig(MANNEQUIN, "--skeleton", MANNEQUIN_RIG, "-o", tmp_path / "no" / "o.glb"), "exist")
    assert_one_line_error(rig(MANNEQUIN, "--skeleton", MANNEQUIN_RIG, "-o", tmp_path / "o.png"), ".glb")


@pytest.mark.slow
def test_full_disk_leaves_no_partial_file(tmp_path: Path) -> None:
    # A file-size limit makes writes fail the way a full disk does (Python ignores SIGXFSZ).
    def limit_file_size() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, resource.RLIM_INFINITY))

    output = tmp_path / "o.glb"
    result = subprocess.run(
        [sys.executable, "-m", "rigcli.cli.rig", str(MANNEQUIN), "--skeleton", str(MANNEQUIN_RIG),
         "-o", str(output)],
        capture_output=True, text=True, timeout=300, preexec_fn=limit_file_size,
    )
    assert_one_line_error(result, "cannot write")
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
@requires_shared
def test_rigged_input_with_own_skeleton_roundtrips(tmp_path: Path) -> None:
    obj, skeleton = RIGGED / "quaternius_Fish1.obj", RIGGED / "quaternius_Fish1_rig.txt"
    before = hashlib.sha256(obj.read_bytes()).hexdigest()
    output = tmp_path / "fish_rig.txt"
    assert rig(obj, "--skeleton", skeleton, "-o", output).returncode == 0
    assert output.read_text().count("\nskin ") == len(trimesh.load(obj, process=False).vertices)
    assert hashlib.sha256(obj.read_bytes()).hexdigest() == before


ALL_FORMATS = ("m.glb", "m.gltf", "m.fbx", "m_rig.txt")


@pytest.fixture(scope="module")
def every_output(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess]:
    """One run writing every format, a preview, Mixamo names, the demo clip and two influences a vertex."""
    folder = tmp_path_factory.mktemp("every_output")
    outputs = [arg for name in ALL_FORMATS for arg in ("-o", folder / name)]
    result = rig(MANNEQUIN, "--skeleton", MANNEQUIN_RIG, *outputs, "--preview", folder / "m.png",
                 "--demo-animation", "--names", "mixamo", "--max-influences", "2")
    return folder, result


@pytest.mark.slow
def test_one_run_writes_every_output(every_output: tuple[Path, subprocess.CompletedProcess]) -> None:
    folder, result = every_output
    assert result.returncode == 0, result.stderr
    assert "warning" not in result.stderr
    assert sorted(p.name for p in folder.iterdir()) == sorted((*ALL_FORMATS, "m.png"))

    for name in ("m.glb", "m.gltf"):
        gltf = pygltflib.GLTF2().load(str(folder / name))
        assert len(gltf.animations) == 1 and gltf.animations[0].channels
        assert {"mixamorig:Hips", "mixamorig:LeftHand", "mixamorig:RightToeBase"} <= {n.name for n in gltf.nodes}
    # Every file holds the same rig: one skeleton, one set of weights cut to two a vertex.
    glb = read_gltf_rig(folder / "m.glb")
    skeleton, weights = read_rignet(folder / "m_rig.txt", len(glb.mesh.vertices))
    assert skeleton.names == glb.skeleton.names
    np.testing.assert_allclose(skeleton.joints, glb.skeleton.joints, atol=1e-5)
    assert (weights.getnnz(axis=1) <= 2).all() and (glb.weights.getnnz(axis=1) <= 2).all()
    np.testing.assert_allclose(weights.toarray(), glb.dense_weights(), atol=1e-5)
    fbx = (folder / "m.fbx").read_bytes()
    assert fbx.startswith(b"Kaydara FBX Binary") and b"mixamorig:LeftForeArm" in fbx
    assert b"demo\x00\x01AnimStack" in fbx
    with Image.open(folder / "m.png") as preview:
        assert preview.format == "PNG" and preview.size == (1024, 512)


@pytest.mark.slow
@requires_rigcheck
@pytest.mark.parametrize("name", ["m.glb", "m.gltf", "m.fbx"])
def test_every_output_passes_rigcheck(every_output: tuple[Path, subprocess.CompletedProcess], name: str) -> None:
    folder, result = every_output
    assert result.returncode == 0, result.stderr
    assert_rigcheck_passes(folder / name, folder / "report")


@pytest.mark.parametrize(
    "options, word",
    [
        (["-o", "m.glb", "-o", "m.obj"], ".fbx"),
        (["-o", "m.glb", "-o", "absent/m.fbx"], "exist"),
        (["-o", "m.glb", "--preview", "m.txt"], "extension"),
        (["-o", "m.glb", "--skeleton-only", "m.txt"], "_rig.txt"),
    ],
)
def test_one_bad_output_stops_the_run_before_any_file(tmp_path: Path, options: list[str], word: str) -> None:
    assert_one_line_error(rig(MANNEQUIN, "--skeleton", MANNEQUIN_RIG, *options, cwd=tmp_path), word)
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
def test_demo_animation_without_gltf_output_warns(tmp_path: Path) -> None:
    output = tmp_path / "m_rig.txt"
    result = rig(MANNEQUIN, "--skeleton", MANNEQUIN_RIG, "-o", output, "--demo-animation")
    assert result.returncode == 0, result.stderr
    (warning,) = [line for line in result.stderr.splitlines() if "warning" in line]
    assert "--demo-animation" in warning and ".glb" in warning
    assert output.is_file()


@pytest.mark.slow
@requires_shared
def test_mixamo_names_on_a_fish_warn_and_keep_its_names(tmp_path: Path) -> None:
    output = tmp_path / "fish.glb"
    skeleton = RIGGED / "quaternius_Fish1_rig.txt"
    result = rig(RIGGED / "quaternius_Fish1.obj", "--skeleton", skeleton, "-o", output, "--names", "mixamo")
    assert result.returncode == 0, result.stderr
    (warning,) = [line for line in result.stderr.splitlines() if "warning" in line]
    assert "not a humanoid" in warning
    assert read_gltf_rig(output).skeleton.names == read_rignet(skeleton)[0].names


@pytest.mark.parametrize("flags", [[], ["-W", "always"]])
def test_library_warnings_are_hidden_unless_python_is_asked_for_them(flags: list[str]) -> None:
    code = ("import warnings\nfrom rigcli.threads import hide_library_warnings\n"
            "hide_library_warnings()\nwarnings.warn('from a library')")
    result = subprocess.run([sys.executable, *flags, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0
    assert ("from a library" in result.stderr) == bool(flags), result.stderr
