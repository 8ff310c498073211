"""`--template auto` on a humanoid that lies down, where the up scorer alone is unsure of the turn."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import RIGGED, requires_shared
from test_landmarks import MIXAMO
from rigcli.io.mesh import load_mesh
from rigcli.models import landmarks_path, up_path
from rigcli.pipeline import Rigger
from rigcli.preprocess.orient import up_turn
from rigcli.preprocess.up_scorer import detect_up


@pytest.mark.slow
@requires_shared
@pytest.mark.skipif(not (landmarks_path().is_file() and up_path().is_file()), reason="no landmark or up-axis model")
def test_a_humanoid_laid_on_its_side_stands_up_on_mixamos_skeleton() -> None:
    upright = load_mesh(RIGGED / "khronos_CesiumMan.obj")
    laid = upright.rotated(up_turn("z").T)  # its up is now +Z
    rigger = Rigger(template="auto")
    guess, confidence = detect_up(rigger.up_scorer, laid.vertices, laid.faces, rigger.seed)
    assert guess == "z" and confidence < rigger.up_scorer.config.threshold  # the scorer alone keeps Y
    assert Rigger().upright(laid) is laid
    stood = rigger.upright(laid)
    assert np.allclose(stood.vertices, upright.vertices)
    skeleton = rigger.skeleton(stood)
    assert skeleton.names == MIXAMO
    head, hips = skeleton.joints[MIXAMO.index("mixamorig:Head")], skeleton.joints[MIXAMO.index("mixamorig:Hips")]
    assert head[1] - hips[1] > 0.8 * np.linalg.norm(head - hips)  # standing: the head right above the hips
