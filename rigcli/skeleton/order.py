"""How a generated skeleton's joints are numbered: bottom up, as MagicArticulate orders its bone
tokens, or as a hierarchy, every parent before its children."""

from __future__ import annotations

import numpy as np

from rigcli.choices import ORDERINGS
from rigcli.rig import Skeleton, breadth_first, default_names
from rigcli.skeleton.frames import to_paper_frame


def ordered(skeleton: Skeleton, ordering: str) -> Skeleton:
    """A generated skeleton with its joints renumbered and named joint0, joint1, ... in `ordering`:
    "spatial" sorts them as the paper's tokens do (by height, then depth, then width: the paper
    frame's z, y, x); "hier" writes every parent before its children, breadth first from the root,
    each joint's children in spatial order, as animation tools read a hierarchy."""
    if ordering not in ORDERINGS:
        raise ValueError(f"ordering must be one of {ORDERINGS}, got {ordering!r}")
    paper = to_paper_frame(skeleton.joints)
    order = np.lexsort((paper[:, 0], paper[:, 1], paper[:, 2]))
    if ordering == "hier":
        rank = np.empty(len(order), np.int64)
        rank[order] = np.arange(len(order))
        # Numbered spatially first, breadth first visits each joint's children in spatial order.
        spatial_parents = np.where(skeleton.parents[order] >= 0, rank[skeleton.parents[order]], -1)
        order = order[breadth_first(spatial_parents)]
    new_index = np.empty(len(order), np.int64)
    new_index[order] = np.arange(len(order))
    parents = np.where(skeleton.parents[order] >= 0, new_index[skeleton.parents[order]], -1)
    return Skeleton(skeleton.joints[order], parents, default_names(len(order)))
