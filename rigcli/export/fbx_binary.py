"""The binary FBX container (version 7.4): a tree of named nodes, each with a list of typed values.

This module knows nothing about scenes; `rigcli.export.fbx` builds the node tree. A value's Python type
picks its FBX type: int 'I' (int32), numpy.int64 'L' (object ids), float 'D', str 'S', bytes 'R', and
numpy arrays of float64 'd', float32 'f', int64 'l' and int32 'i' (zlib-compressed when big).
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field

import numpy as np

VERSION = 7400  # 32-bit offsets (files up to 4 GiB); what Blender writes, and ufbx and the FBX SDK read
HEADER = b"Kaydara FBX Binary  \x00\x1a\x00"
SENTINEL = bytes(13)  # the empty node record that closes a list of children
# The FBX SDK checks a file's FileId, CreationTime and footer ID against each other. This is the set
# Blender's exporter writes (for a fixed time), which Autodesk's readers accept.
FILE_ID = b"\x28\xb3\x2a\xeb\xb6\x24\xcc\xc2\xbf\xc8\xb0\x2a\xa9\x2b\xfc\xf1"
CREATION_TIME = "1970-01-01 10:00:00:000"
FOOTER_ID = b"\xfa\xbc\xab\x09\xd0\xc8\xd4\x66\xb1\x76\xfb\x83\x1c\xf7\x26\x7e"
FOOTER_MAGIC = b"\xf8\x5a\x8c\x6a\xde\xf5\xd9\x7e\xec\xe9\x0c\xe3\x75\x8f\x29\x0b"

ARRAY_CODES = {np.dtype(np.float64): b"d", np.dtype(np.float32): b"f", np.dtype(np.int64): b"l",
               np.dtype(np.int32): b"i"}
COMPRESS_ABOVE = 128  # bytes; smaller arrays are stored raw, as Autodesk's FBX Converter does
ZLIB_LEVEL = 1  # the fastest: big meshes write much faster than at the default level, for slightly larger files


@dataclass
class Node:
    """One record: a name, its values, and the records nested in it."""

    name: str
    values: list = field(default_factory=list)
    children: list[Node] = field(default_factory=list)

    def add(self, name: str, *values: object) -> Node:
        """Append a child node and return it, so nested blocks read top to bottom."""
        child = Node(name, list(values))
        self.children.append(child)
        return child


def encode_file(nodes: list[Node], creator: str) -> bytes:
    """The bytes of an FBX file whose top level is the header records followed by `nodes`."""
    out = bytearray(HEADER + struct.pack("<I", VERSION))
    for node in header_nodes(creator) + nodes:
        write_node(out, node)
    out += SENTINEL
    out += FOOTER_ID + bytes(4)
    out += bytes(16 - len(out) % 16)  # pad to a multiple of 16, a whole 16 bytes when already aligned
    out += struct.pack("<I", VERSION) + bytes(120) + FOOTER_MAGIC
    return bytes(out)


def header_nodes(creator: str) -> list[Node]:
    extension = Node("FBXHeaderExtension")
    extension.add("FBXHeaderVersion", 1003)
    extension.add("FBXVersion", VERSION)
    extension.add("EncryptionType", 0)
    stamp = extension.add("CreationTimeStamp")
    for name, value in zip(("Version", "Year", "Month", "Day", "Hour"), (1000, 1970, 1, 1, 10)):
        stamp.add(name, value)
    for name in ("Minute", "Second", "Millisecond"):
        stamp.add(name, 0)
    extension.add("Creator", creator)
    return [
        extension,
        Node("FileId", [FILE_ID]),
        Node("CreationTime", [CREATION_TIME]),
        Node("Creator", [creator]),
    ]


def write_node(out: bytearray, node: Node) -> None:
    """Append `node`'s record; its header holds the absolute offset of its end, patched once known."""
    name = node.name.encode()
    header_at = len(out)
    out += bytes(12)
    out += bytes([len(name)]) + name
    values_at = len(out)
    for value in node.values:
        out += encode_value(value)
    values_length = len(out) - values_at
    for child in node.children:
        write_node(out, child)
    if node.children or not node.values:
        out += SENTINEL
    struct.pack_into("<3I", out, header_at, len(out), len(node.values), values_length)


def encode_value(value: object) -> bytes:
    if isinstance(value, np.ndarray) and value.dtype in ARRAY_CODES:
        raw = np.ascontiguousarray(value, value.dtype.newbyteorder("<")).tobytes()
        encoding, payload = (1, zlib.compress(raw, ZLIB_LEVEL)) if len(raw) > COMPRESS_ABOVE else (0, raw)
        return ARRAY_CODES[value.dtype] + struct.pack("<3I", value.size, encoding, len(payload)) + payload
    if isinstance(value, np.int64):
        return b"L" + struct.pack("<q", value)
    if isinstance(value, int):
        return b"I" + struct.pack("<i", value)
    if isinstance(value, float):
        return b"D" + struct.pack("<d", value)
    if isinstance(value, str):
        value = value.encode()
        return b"S" + struct.pack("<I", len(value)) + value
    if isinstance(value, bytes):
        return b"R" + struct.pack("<I", len(value)) + value
    raise TypeError(f"no FBX type for {type(value).__name__} {getattr(value, 'dtype', '')}".rstrip())
