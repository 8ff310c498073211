"""What each process imports before it works: every second of it is paid by every `rig` and every
batch worker."""

from __future__ import annotations

import json
import subprocess
import sys


def imported_after(code: str) -> set[str]:
    """The top-level packages a fresh interpreter holds after running `code`."""
    report = "import json, sys; print(json.dumps(sorted({name.split('.')[0] for name in sys.modules})))"
    result = subprocess.run([sys.executable, "-c", f"{code}\n{report}"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return set(json.loads(result.stdout.splitlines()[-1]))


def test_the_batch_process_loads_none_of_the_pipeline() -> None:
    # Its workers rig; the batch only plans, starts them and waits, so it starts them at once.
    loaded = imported_after("import rigcli.cli.batch, rigcli.workers")
    assert not loaded & {"numpy", "scipy", "trimesh", "pygltflib", "open3d", "skimage"}


def test_rig_help_loads_no_numerical_library() -> None:
    loaded = imported_after("import rigcli.cli.rig")
    assert not loaded & {"numpy", "scipy", "trimesh", "open3d", "rich"}


def test_open3d_is_loaded_without_its_viewers_and_they_still_load_on_request() -> None:
    code = (
        "from rigcli.preprocess import raycasting\n"
        "import numpy as np\n"
        "scene = raycasting.scene(np.eye(3), np.array([[0, 1, 2]]))\n"
        "distance = scene.compute_distance(raycasting.points([[0.0, 0.0, 0.0]])).numpy()\n"
        "assert abs(distance[0] - 3 ** -0.5) < 1e-6, distance\n"
        "assert 'dash' not in sys.modules and 'plotly' not in sys.modules\n"
    )
    assert not imported_after(f"import sys\n{code}") & {"dash", "plotly"}
    viewer = "import open3d.visualization\nopen3d.visualization.draw_plotly"
    assert "plotly" in imported_after(f"import sys\n{code}{viewer}")


def test_rig_holds_its_thread_pools_to_one_thread_before_numpy_loads_unless_told(monkeypatch) -> None:
    import os

    import rigcli.cli.rig as rig
    from rigcli.threads import THREAD_VARIABLES

    for name in THREAD_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")  # the user's own choice stands
    seen = {}
    monkeypatch.setattr(rig, "run", lambda command: seen.update({name: os.environ.get(name) for name in THREAD_VARIABLES}))
    rig.main()
    assert seen == {"OMP_NUM_THREADS": "3", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
