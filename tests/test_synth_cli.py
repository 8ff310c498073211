"""`python -m rigcli.data.synth`: one model per family, each a GLB that real consumers accept."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from conftest import assert_rigcheck_passes, requires_rigcheck
from rigcli.data.synth.generate import FAMILIES


@pytest.mark.slow
@requires_rigcheck
def test_one_glb_per_family_passes_rigcheck(tmp_path: Path) -> None:
    result = subprocess.run([sys.executable, "-m", "rigcli.data.synth", "--n", "8", "--out", str(tmp_path)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    written = sorted(tmp_path.glob("*.glb"))
    assert sorted(p.name.rsplit("_", 1)[0] for p in written) == sorted(FAMILIES)
    for path in written:
        assert_rigcheck_passes(path, tmp_path / "report")
