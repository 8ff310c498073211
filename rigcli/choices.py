"""The names the command line offers for each setting, apart from the modules that act on them:
those load numpy, trimesh and torch, and `rig --help` should not wait for them."""

SKINNINGS = ("diffusion", "prior")
UPS = ("y", "auto", "z", "x", "-y", "-z", "-x")
GENERATORS = ("transformer", "geometric")
NAMINGS = ("generic", "mixamo")
ORDERINGS = ("spatial", "hier")
# Skeletons the transformer draws per mesh, the curve skeleton's joints they agree on kept: one
# draw of the CPU-trained model misses joints or adds some (weights/README.md).
DRAWS = 8
# Each output format by name, as the suffix that picks its writer.
FORMATS = {"glb": ".glb", "gltf": ".gltf", "fbx": ".fbx", "rignet": "_rig.txt"}
SUFFIXES = tuple(FORMATS.values())
