"""The up axis: named turns, the shipped up scorer on turned artist models, and `rig --up`."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

import rigcli.models

from conftest import RIGGED, requires_shared, rigged_models
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.models import read_checkpoint, up_path
from rigcli.pipeline import Rigger
from rigcli.preprocess.orient import UP_AXES, surface_sample, up_turn
from rigcli.preprocess.up_scorer import UpScorerConfig, detect_up, load_up_scorer, up_probabilities
from rigcli.preprocess.up_scorer_net import UpScorerNet, net_probabilities
from rigcli.rig import Mesh

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize("axis", UP_AXES)
def test_each_turn_is_a_rotation_taking_its_axis_up(axis: str) -> None:
    turn = up_turn(axis)
    direction = np.zeros(3)
    direction["xyz".index(axis[-1])] = -1.0 if axis.startswith("-") else 1.0
    assert np.array_equal(turn @ direction, [0.0, 1.0, 0.0])
    assert np.allclose(turn @ turn.T, np.eye(3)) and np.isclose(np.linalg.det(turn), 1.0)


def test_a_turn_and_its_inverse_give_the_same_vertices_back_in_order() -> None:
    mesh = load_mesh(EXAMPLES / "mannequin.obj")
    for axis in UP_AXES:
        back = mesh.rotated(up_turn(axis).T).rotated(up_turn(axis))
        assert np.array_equal(back.vertices, mesh.vertices) and np.array_equal(back.faces, mesh.faces)


@requires_shared
@pytest.mark.skipif(not up_path().is_file(), reason="no up-axis model is installed")
def test_rig_runs_the_shipped_up_scorer_in_numpy_as_torch_runs_it() -> None:
    mesh = load_mesh(RIGGED / "khronos_Fox.obj")
    cloud = surface_sample(mesh.vertices, mesh.faces)
    weights, config = read_checkpoint(up_path(), "up")
    net = UpScorerNet(UpScorerConfig(**config))
    net.load_state_dict(weights)
    np.testing.assert_allclose(up_probabilities(load_up_scorer(up_path()), cloud), net_probabilities(net.eval(), cloud),
                               atol=1e-5)


@requires_shared
@pytest.mark.slow
def test_the_scorer_finds_the_up_axis_of_artist_models_laid_every_way() -> None:
    scorer = load_up_scorer(up_path())
    found = []
    for name in rigged_models():
        upright = load_mesh(RIGGED / f"{name}.obj")
        for axis in UP_AXES:
            laid = upright.rotated(up_turn(axis).T)
            found.append(detect_up(scorer, laid.vertices, laid.faces)[0] == axis)
    assert np.mean(found) >= 0.8, f"{np.mean(found):.1%} of {len(found)}"


@pytest.mark.skipif(not up_path().is_file(), reason="no up-axis model is installed")
def test_the_default_up_is_auto_where_the_file_carries_none_and_y_where_its_format_says_so(monkeypatch) -> None:
    assert [Rigger().up_axis(Path(f"model{suffix}")) for suffix in (".obj", ".STL", ".ply", ".off")] == ["auto"] * 4
    assert [Rigger().up_axis(Path(f"model{suffix}")) for suffix in (".glb", ".gltf", ".FBX")] == ["y"] * 3
    assert Rigger().up_axis() == "auto"  # a mesh in memory carries no up either
    assert Rigger(up="auto").up_axis(Path("model.glb")) == "auto" and Rigger(up="z").up_axis(Path("model.obj")) == "z"
    # Without the model the default is the file's Y up, as it was before one shipped; asked for, it is missed.
    monkeypatch.setattr(rigcli.models, "models_folder", lambda: Path("/nowhere"))
    assert Rigger().up_axis(Path("model.obj")) == "y" and Rigger(up="auto").up_axis(Path("model.obj")) == "auto"


@pytest.mark.skipif(not up_path().is_file(), reason="no up-axis model is installed")
def test_auto_turns_a_sure_guess_back_up_and_keeps_the_file_up_where_unsure() -> None:
    upright = load_mesh(EXAMPLES / "mannequin.obj")
    rigger = Rigger(up="auto")
    for axis in ("x", "-z"):
        assert np.array_equal(rigger.upright(upright.rotated(up_turn(axis).T)).vertices, upright.vertices)
    box = trimesh.creation.box(extents=(1.0, 2.0, 0.5))  # a shape with no up: the scorer is unsure
    box = Mesh.from_arrays(box.vertices, box.faces)
    assert detect_up(rigger.up_scorer, box.vertices, box.faces)[0] != "y"
    assert np.array_equal(rigger.upright(box).vertices, box.vertices)


@requires_shared
@pytest.mark.slow
def test_the_default_keeps_every_upright_artist_model_as_it_is() -> None:
    # So the upright figures cannot move: each mesh goes on into the pipeline untouched.
    rigger = Rigger()
    turned = [name for name in rigged_models()
              if rigger.upright(mesh := load_mesh(RIGGED / f"{name}.obj"), RIGGED / f"{name}.obj") is not mesh]
    assert not turned


def rig(*args: str | Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rigcli.cli.rig", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """An OBJ whose coordinates read back exactly."""
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in vertices.tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces.tolist()]
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.slow
def test_rig_turns_a_z_up_model_y_up_and_keeps_its_rig_text_in_the_input_frame(tmp_path: Path) -> None:
    upright = load_mesh(EXAMPLES / "mannequin.obj")
    turn = up_turn("z")
    laid = upright.vertices @ turn  # its up is now +Z
    write_obj(tmp_path / "upright.obj", upright.vertices, upright.faces)
    write_obj(tmp_path / "z_up.obj", laid, upright.faces)
    runs = {}
    for source, up in (("upright", "y"), ("z_up", "auto"), ("z_up", "z"), ("z_up", None)):
        outputs = (tmp_path / f"{source}_{up}.glb", tmp_path / f"{source}_{up}_rig.txt")
        result = rig(tmp_path / f"{source}.obj", "-o", outputs[0], "-o", outputs[1], "--generator", "geometric",
                     *(("--up", up) if up else ()))
        assert result.returncode == 0, result.stderr
        assert ("up axis: z" in result.stderr) == (up in ("auto", None))  # an OBJ's default is auto
        runs[source, up] = outputs
    for up in ("auto", None):
        assert runs["z_up", up][0].read_bytes() == runs["z_up", "z"][0].read_bytes()
        assert runs["z_up", up][1].read_text() == runs["z_up", "z"][1].read_text()
    # The GLB holds the input's vertices turned Y up by exactly the chosen rotation: the upright ones.
    glb = trimesh.load(runs["z_up", "z"][0], force="mesh", process=False)
    assert np.allclose(glb.vertices, laid @ turn.T, atol=1e-6)
    # The rig text lies in the input's frame: the upright skeleton, turned as the input was.
    upright_skeleton, upright_weights = read_rignet(runs["upright", "y"][1])
    skeleton, weights = read_rignet(runs["z_up", "z"][1])
    assert np.allclose(skeleton.joints, upright_skeleton.joints @ turn, atol=1e-5)
    assert np.array_equal(skeleton.parents, upright_skeleton.parents)
    assert np.allclose(weights.toarray(), upright_weights.toarray())


@pytest.mark.slow
def test_a_gltf_input_stays_y_up_unless_auto_is_asked_for(tmp_path: Path) -> None:
    upright = load_mesh(EXAMPLES / "mannequin.obj")
    laid = upright.vertices @ up_turn("z")
    trimesh.Trimesh(laid, upright.faces, process=False).export(tmp_path / "z_up.glb")
    for up, written in ((None, laid), ("auto", upright.vertices)):
        output = tmp_path / f"rigged_{up}.glb"
        result = rig(tmp_path / "z_up.glb", "-o", output, "--generator", "geometric", *(("--up", up) if up else ()))
        assert result.returncode == 0, result.stderr
        assert ("up axis:" in result.stderr) == (up == "auto")
        glb = trimesh.load(output, force="mesh", process=False)
        assert np.allclose(glb.vertices, written, atol=1e-5)


@pytest.mark.skipif(not up_path().is_file(), reason="no up-axis model is installed")
def test_export_sets_the_up_scorers_threshold_and_keeps_its_weights(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from rigcli.cli.train import command as train_command

    result = CliRunner().invoke(train_command, ["export", str(up_path()), str(tmp_path / "up.pt"), "--threshold", "0.7"])
    assert result.exit_code == 0, result.output
    shipped, exported = load_up_scorer(up_path()), load_up_scorer(tmp_path / "up.pt")
    assert exported.config.threshold == 0.7
    assert all(np.array_equal(exported.weights[name], weights) for name, weights in shipped.weights.items())
