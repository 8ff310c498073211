"""`rig`'s stages: shown on a terminal, silent elsewhere, and each mesh prepared once for all of them."""

from __future__ import annotations

import os
import pty
import subprocess
import sys
from pathlib import Path

import pytest

import rigcli.preprocess.remesh
import rigcli.preprocess.sample
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.pipeline import Rigger

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
MANNEQUIN, MANNEQUIN_RIG = EXAMPLES / "mannequin.obj", EXAMPLES / "mannequin_rig.txt"
QUICK = ("--skeleton", MANNEQUIN_RIG)  # no model to load: seconds, not tens


def rig(*args: str | Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rigcli.cli.rig", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def test_off_a_terminal_rig_prints_only_its_final_line(tmp_path: Path) -> None:
    result = rig(MANNEQUIN, "-o", tmp_path / "out.glb", *QUICK)
    assert result.returncode == 0, result.stderr
    assert result.stdout == ""
    assert len(result.stderr.splitlines()) == 1, result.stderr
    assert result.stderr.startswith("rig: wrote ") and "vertices in" in result.stderr


def test_quiet_prints_nothing_but_errors(tmp_path: Path) -> None:
    result = rig(MANNEQUIN, "-o", tmp_path / "out.glb", "--quiet", *QUICK)
    assert result.returncode == 0, result.stderr
    assert (result.stdout, result.stderr) == ("", "")
    assert (tmp_path / "out.glb").is_file()
    failed = rig(tmp_path / "missing.obj", "-o", tmp_path / "other.glb", "--quiet")
    assert failed.returncode == 1 and failed.stdout == ""
    assert len(failed.stderr.splitlines()) == 1 and "error" in failed.stderr, failed.stderr


def test_on_a_terminal_rig_shows_each_stage_and_its_time(tmp_path: Path) -> None:
    main, terminal = pty.openpty()
    process = subprocess.Popen([sys.executable, "-m", "rigcli.cli.rig", str(MANNEQUIN), "-o", str(tmp_path / "out.glb"),
                                *map(str, QUICK)], stdin=terminal, stdout=terminal, stderr=terminal)
    os.close(terminal)
    shown = b""
    while True:
        try:
            chunk = os.read(main, 65536)
        except OSError:  # the terminal closes with the process
            break
        if not chunk:
            break
        shown += chunk
    assert process.wait(timeout=300) == 0, shown
    os.close(main)
    text = shown.decode(errors="replace")
    for name in ("loading", "skinning", "writing"):
        assert name in text, text
    assert " s" in text and "rig: wrote" in text


def counted(monkeypatch: pytest.MonkeyPatch, module, name: str) -> list:
    """Replace `module.name` with a wrapper that logs each call's positional arguments past the arrays."""
    calls, function = [], getattr(module, name)

    def wrapper(*args, **kwargs):
        calls.append(args[2:])
        return function(*args, **kwargs)

    monkeypatch.setattr(module, name, wrapper)
    return calls


def test_the_light_path_voxelizes_the_mesh_once(monkeypatch: pytest.MonkeyPatch) -> None:
    # Both the curve skeleton and the skinning prior read the solid's voxels; neither remeshes.
    grids = counted(monkeypatch, rigcli.preprocess.remesh, "truncated_distance")
    rig = Rigger(generator="geometric").rig(load_mesh(MANNEQUIN))
    assert len(grids) == 1
    assert rig.weights.shape == (len(rig.mesh.vertices), len(rig.skeleton))


def test_a_one_part_mesh_rigged_to_a_given_skeleton_is_never_voxelized(monkeypatch: pytest.MonkeyPatch) -> None:
    # The prior's rays alone decide what a vertex of one skin sees; no skeleton was generated from a solid.
    grids = counted(monkeypatch, rigcli.preprocess.remesh, "truncated_distance")
    rig = Rigger().rig(load_mesh(MANNEQUIN), read_rignet(MANNEQUIN_RIG)[0])
    assert grids == []
    assert rig.weights.shape == (len(rig.mesh.vertices), len(rig.skeleton))


@pytest.mark.slow
def test_the_shipped_model_and_the_prior_share_one_remesh_and_one_voxelization(monkeypatch: pytest.MonkeyPatch) -> None:
    grids = counted(monkeypatch, rigcli.preprocess.remesh, "truncated_distance")
    samples = counted(monkeypatch, rigcli.preprocess.sample, "sample_surface_points")
    Rigger().rig(load_mesh(MANNEQUIN))
    # One grid for the remesh, one for the voxels; one sample, the joint selector's.
    assert len(grids) == 2
    assert len(samples) == 1
