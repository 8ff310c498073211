"""How the package is put together: inference stands apart from training and from the scores."""

from __future__ import annotations

import subprocess
import sys

INFERENCE = ("rigcli.pipeline", "rigcli.cli.rig", "rigcli.cli.batch", "rigcli.workers", "rigcli.skeleton.generate",
             "rigcli.skeleton.select", "rigcli.skinning.heat", "rigcli.skinning.refine", "rigcli.preprocess.up_scorer")


def test_inference_imports_no_training_or_evaluation_code() -> None:
    imports = "; ".join(f"import {module}" for module in INFERENCE)
    listing = "import sys; print('\\n'.join(m for m in sys.modules if m.startswith('rigcli')))"
    result = subprocess.run([sys.executable, "-c", f"{imports}; {listing}"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    loaded = result.stdout.split()
    assert "rigcli.skeleton.generate" in loaded
    unwanted = [m for m in loaded if "train" in m.rsplit(".", 1)[-1] or m.startswith(("rigcli.eval", "rigcli.data"))]
    assert unwanted == []


def test_rigging_imports_no_torch() -> None:
    # Importing torch takes seconds, longer than a rig: the shipped selector runs in numpy.
    imports = "; ".join(f"import {module}" for module in INFERENCE)
    check = "import sys; print('torch' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", f"{imports}; {check}"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["False"]
