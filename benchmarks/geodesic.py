"""Time the geodesic skinning prior at 5k, 20k and 100k vertices: python benchmarks/geodesic.py

Two shapes with a chain of 50 joints: a tube bent into a U (limb-like, few voxels) and a ball with the
chain coiled deep inside (the worst case: every voxel is solid and far from the bones). The baseline
is the same heat blending over straight-line distance to the joints, timed in the same process. Peak memory
is what numpy and scipy allocate through Python's allocator (tracemalloc), per call.
"""

import time
import tracemalloc

import numpy as np
import scipy.spatial
import trimesh

from rigcli.preprocess.normalize import UnitCube
from rigcli.rig import Skeleton
from rigcli.skinning.geodesic import geodesic_prior, weights_from_distances

VERTEX_COUNTS = (5_000, 20_000, 100_000)
JOINTS = 50
RADIUS = 0.15  # of the tube, whose centre line is a half circle of length 2.3


def bent_tube(vertex_count: int) -> tuple[np.ndarray, np.ndarray, Skeleton]:
    """A capsule bent into a U, with a chain of joints along its centre line."""
    sections = int(np.sqrt(vertex_count))
    tube = trimesh.creation.capsule(height=2.0, radius=RADIUS, count=[sections, sections])
    length = 2.0 + 2 * RADIUS
    bend = length / np.pi

    def bent(points: np.ndarray) -> np.ndarray:
        angle = np.pi * (points[:, 2] / length + 0.5)
        reach = bend + points[:, 0]
        return np.stack([reach * np.cos(angle), points[:, 1], reach * np.sin(angle)], axis=1)

    centre = np.stack([np.zeros(JOINTS), np.zeros(JOINTS), np.linspace(-1.0, 1.0, JOINTS)], axis=1)
    return bent(tube.vertices), tube.faces, chain(bent(centre))


def ball(vertex_count: int) -> tuple[np.ndarray, np.ndarray, Skeleton]:
    """A unit sphere with a chain of joints coiled in a helix inside it."""
    sections = int(np.sqrt(vertex_count / 4))
    sphere = trimesh.creation.uv_sphere(radius=1.0, count=[sections, 2 * sections])
    turn = np.linspace(0, 4 * np.pi, JOINTS)
    helix = np.stack([0.5 * np.cos(turn), 0.5 * np.sin(turn), np.linspace(-0.6, 0.6, JOINTS)], axis=1)
    return sphere.vertices, sphere.faces, chain(helix)


def chain(joints: np.ndarray) -> Skeleton:
    return Skeleton(joints, np.arange(len(joints)) - 1, [f"joint{i}" for i in range(len(joints))])


def euclidean_prior(vertices: np.ndarray, faces: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    cube = UnitCube.fit(vertices)
    distances = scipy.spatial.distance.cdist(cube.apply(vertices), cube.apply(skeleton.joints))
    return weights_from_distances(vertices, faces, distances)


def measured(function, *args) -> tuple[float, float]:
    """Seconds and peak MiB of one call."""
    tracemalloc.start()
    start = time.perf_counter()
    function(*args)
    seconds = time.perf_counter() - start
    peak = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    return seconds, peak


def main() -> None:
    print(f"{JOINTS} joints in a chain, default resolution")
    print(
        f"{'shape':>6} {'vertices':>9} {'geodesic s':>11} {'peak MiB':>9}"
        f" {'euclidean s':>12} {'peak MiB':>9} {'ratio':>6}"
    )
    geodesic_prior(*ball(1000))  # load the libraries before timing anything
    for name, shape in (("tube", bent_tube), ("ball", ball)):
        for count in VERTEX_COUNTS:
            vertices, faces, skeleton = shape(count)
            geodesic_time, geodesic_peak = measured(geodesic_prior, vertices, faces, skeleton)
            euclidean_time, euclidean_peak = measured(euclidean_prior, vertices, faces, skeleton)
            print(
                f"{name:>6} {len(vertices):>9} {geodesic_time:>11.3f} {geodesic_peak:>9.1f}"
                f" {euclidean_time:>12.4f} {euclidean_peak:>9.1f} {geodesic_time / euclidean_time:>6.0f}"
            )


if __name__ == "__main__":
    main()
