"""A plain (not editable) install of a clean clone rigs a model with the models it installed."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run(*command: str | Path, cwd: Path) -> subprocess.CompletedProcess:
    environment = {name: value for name, value in os.environ.items() if name not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run([str(part) for part in command], cwd=cwd, env=environment, capture_output=True, text=True)


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(), reason="not a git checkout")
def test_an_installed_rig_finds_the_models_it_installed(tmp_path: Path) -> None:
    clone = tmp_path / "clone"
    assert run("git", "clone", "-q", ROOT, clone, cwd=tmp_path).returncode == 0
    venv = tmp_path / "venv"
    assert run(sys.executable, "-m", "venv", "--without-pip", venv, cwd=tmp_path).returncode == 0
    python = venv / "bin" / "python"
    # The dependencies, pip and setuptools come from this environment, offline: its packages are on
    # the new one's path, after its own (where rigcli goes); the .pth files there, such as an
    # editable rigcli's, are not read.
    site = Path(run(python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])", cwd=tmp_path).stdout.strip())
    ours = dict.fromkeys(sysconfig.get_paths()[key] for key in ("purelib", "platlib"))
    (site / "dependencies.pth").write_text("".join(f"{folder}\n" for folder in ours))
    install = run(python, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--no-index", clone, cwd=tmp_path)
    assert install.returncode == 0, install.stderr
    shutil.copy(clone / "examples" / "mannequin.obj", tmp_path / "mannequin.obj")
    shutil.rmtree(clone)  # nothing of the source tree is left to find the models in

    where = run(python, "-c", "import rigcli, rigcli.models; print(rigcli.__file__); print(rigcli.models.models_folder())",
                cwd=tmp_path)
    package, models = map(Path, where.stdout.split())
    assert package.is_relative_to(site) and models == venv / "share" / "rigcli" / "weights", where.stdout
    # The default pipeline needs the joint selector and the skinning model.
    result = run(venv / "bin" / "rig", "mannequin.obj", "-o", "out.glb", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "out.glb").stat().st_size > 0
