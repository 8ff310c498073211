"""Rig a million-face and a 100k-face mesh on their decimated proxies and whole: time, memory, quality.

    python benchmarks/large_mesh.py [--sizes 1m,100k] [--whole] [--generated] [--rigcheck]

Each mesh is an artist rig of ../shared/data/rigged subdivided (every triangle into four, the
artist's weights interpolated along the edges) to the size, so the artist's skeleton and weights
hold on every vertex. Each run is `Rigger.rig` with the default skinning in a fresh process, timed
(wall and processor time) with its peak resident memory (the whole process's, from the call's
start; peak_memory.py): with the artist's skeleton given, on the proxy, and with `--whole` on the
whole mesh (slow: minutes at 1M faces); with `--generated`, also with the skeleton the default
models generate, on the proxy. Quality is the deformation error (rigcli.eval.skinning, in the unit
cube) against the artist's weights, of the weights carried to the full mesh and of the proxy's own
weights on the proxy (the artist's there are those of each proxy vertex's nearest original
vertex); acceptance: the first within 10% of the second. `--rigcheck` writes the proxy runs' GLBs
and runs ../shared/tools/rigcheck on them.
"""

from __future__ import annotations

import argparse
import multiprocessing
import subprocess
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import scipy.spatial
import trimesh
from rich.console import Console
from rich.table import Table

from peak_memory import measured, status_mib
from preprocess import SHARED
from rigcli.eval.skinning import deformation_error
from rigcli.export.glb import write_glb
from rigcli.io.mesh import load_mesh
from rigcli.io.rignet import read_rignet
from rigcli.pipeline import Rigger
from rigcli.preprocess import proxy
from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Mesh, Skeleton

RIGGED = SHARED / "data" / "rigged"
RIGCHECK = SHARED / "tools" / "rigcheck" / "check.sh"
# Size -> (artist rig, times subdivided): 1.2M and 118k faces.
MESHES = {"1m": ("khronos_CesiumMan", 4), "100k": ("quaternius_Male_Casual", 3)}


def subdivided_rig(name: str, times: int) -> tuple[Mesh, Skeleton, np.ndarray]:
    """The artist's mesh subdivided `times` times, its skeleton, and its weights `(V,J)` on it."""
    mesh = load_mesh(RIGGED / f"{name}.obj")
    skeleton, weights = read_rignet(RIGGED / f"{name}_rig.txt", len(mesh.vertices))
    vertices, faces, weights = mesh.vertices, mesh.faces, weights.toarray()
    for _ in range(times):
        vertices, faces, attributes = trimesh.remesh.subdivide(vertices, faces, vertex_attributes={"w": weights})
        weights = attributes["w"]
    return Mesh.from_arrays(vertices, faces, name), skeleton, weights


def run(size: str, whole: bool, given: bool, glb: Path | None) -> dict:
    """One rig of the `size` mesh (in a fresh process): seconds, peak MiB, and with the artist's
    skeleton `given`, the deformation errors."""
    mesh, skeleton, artist = subdivided_rig(*MESHES[size])
    if whole:
        proxy.PROXY_FACES = len(mesh.faces)
    seen = {}
    carry = proxy.carry_weights

    def carry_and_keep(*arrays):  # the proxy and its own weights, for their deformation error
        seen["proxy"] = arrays[:3]
        return carry(*arrays)

    proxy.carry_weights = carry_and_keep
    rigger = Rigger()
    rigger.rig(load_mesh(RIGGED / f"{MESHES[size][0]}.obj"), skeleton if given else None)  # loads the models
    cpu = time.process_time()
    rig, seconds, _ = measured(rigger.rig, mesh, skeleton if given else None)
    cpu = time.process_time() - cpu
    result = {"faces": len(mesh.faces), "seconds": seconds, "cpu": cpu, "peak": status_mib("VmHWM")}
    if "proxy" in seen:
        result["proxy faces"] = len(seen["proxy"][1])
    if glb is not None:
        start = time.perf_counter()
        write_glb(glb, rig)
        result["write"] = time.perf_counter() - start
    if given:
        cube = UnitCube.fit(mesh.vertices)
        posed = cube.apply_skeleton(skeleton)
        result["full"] = deformation_error(rig.weights, artist, posed, cube.apply(mesh.vertices))
        if "proxy" in seen:
            vertices, _, weights = seen["proxy"]
            nearest = scipy.spatial.cKDTree(mesh.vertices).query(vertices)[1]
            result["proxy"] = deformation_error(weights, artist[nearest], posed, cube.apply(vertices))
    return result


def in_fresh_process(*args) -> dict:
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(run, *args).result()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1m,100k", help="comma-separated, of: " + ", ".join(MESHES))
    parser.add_argument("--whole", action="store_true", help="also rig each mesh whole (slow)")
    parser.add_argument("--generated", action="store_true", help="also rig with a generated skeleton")
    parser.add_argument("--rigcheck", action="store_true", help="check the proxy runs' GLBs with rigcheck")
    args = parser.parse_args()

    table = Table(title=f"Rigger.rig, default skinning; proxy of {proxy.PROXY_FACES} faces above that")
    for column in ("mesh", "faces", "skeleton", "rigged", "s", "CPU s", "peak MiB", "write s", "deformation",
                   "proxy's own", "ratio", "rigcheck"):
        table.add_column(column, justify="left" if column in ("mesh", "skeleton", "rigged") else "right")
    runs = [(True, False)] + [(True, True)] * args.whole + [(False, False)] * args.generated
    with tempfile.TemporaryDirectory() as folder:
        for size in args.sizes.split(","):
            for given, whole in runs:
                glb = Path(folder) / f"{size}.glb" if args.rigcheck and not whole else None
                result = in_fresh_process(size, whole, given, glb)
                checked = ""
                if glb is not None:
                    done = subprocess.run(["bash", str(RIGCHECK), str(glb), str(Path(folder) / "report.json")],
                                          capture_output=True, text=True)
                    checked = "passes" if done.returncode == 0 else "FAILS"
                full, own = result.get("full"), result.get("proxy")
                table.add_row(
                    f"{MESHES[size][0]} ×{4 ** MESHES[size][1]}", str(result["faces"]),
                    "artist's" if given else "generated",
                    "whole" if whole else f"proxy, {result['proxy faces']} faces",
                    f"{result['seconds']:.1f}", f"{result['cpu']:.1f}", f"{result['peak']:.0f}",
                    f"{result['write']:.1f}" if "write" in result else "",
                    "" if full is None else f"{full:.5f}", "" if own is None else f"{own:.5f}",
                    "" if full is None or own is None else f"{full / own:.3f}", checked,
                )
                print(f"{size}, whole {whole}, given {given}: {result}", flush=True)  # runs take minutes
    Console(width=160).print(table)
    print("s: the rig call alone (mesh in memory, models loaded); CPU s: its processor time, all threads (on a busy "
          "machine, closer to an idle one's wall time); peak MiB: the process's, from the call's start; "
          "deformation: mean distance in the unit cube over 10 random poses, against the artist's weights")


if __name__ == "__main__":
    main()
