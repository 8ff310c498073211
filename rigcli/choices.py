"""The names the command line offers for each setting, apart from the modules that act on them:
those load numpy, trimesh and torch, and `rig --help` should not wait for them."""

UPS = ("y", "auto", "z", "x", "-y", "-z", "-x")
GENERATORS = ("learned", "geometric")
NAMINGS = ("generic", "mixamo")
TEMPLATES = ("none", "mixamo", "auto")
ORDERINGS = ("spatial", "hier")
# The mesh files an input may be, by suffix.
SUPPORTED_EXTENSIONS = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf", ".fbx")
# The inputs whose up is +Y by definition; the others carry no up axis.
Y_UP_EXTENSIONS = (".glb", ".gltf", ".fbx")
# Each output format by name, as the suffix that picks its writer.
FORMATS = {"glb": ".glb", "gltf": ".gltf", "fbx": ".fbx", "rignet": "_rig.txt"}
SUFFIXES = tuple(FORMATS.values())
