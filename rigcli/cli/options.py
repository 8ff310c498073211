"""The options `rig` and `rig-batch` share: how the skeleton and the weights are made."""

from __future__ import annotations

from collections.abc import Callable

import click

from rigcli.choices import GENERATORS, ORDERINGS, TEMPLATES, UPS


def rigger_options(command: Callable) -> Callable:
    """Add --up, --ordering, --generator and --template, the settings of a `Rigger`."""
    options = [
        click.option("--up", type=click.Choice(UPS), default=None, show_default="auto; y for glTF, GLB, FBX",
                     help="The input's up axis, turned to +Y before rigging; auto: the up-axis model guesses it, "
                          "and the file's Y up is kept where it is unsure. OBJ, PLY, STL and OFF carry no up axis, "
                          "so auto is their default; glTF, GLB and FBX are Y up by definition, so y is theirs. "
                          "GLB, glTF and FBX are written Y up, _rig.txt in the input's frame."),
        click.option("--ordering", type=click.Choice(ORDERINGS), default="spatial", show_default=True,
                     help="Joint order of a generated skeleton: spatial, or hier (every parent before its children)."),
        click.option("--generator", type=click.Choice(GENERATORS), default="learned", show_default=True,
                     help="Skeleton: the curve skeleton thinned and moved by the learned joint selector, "
                          "or the geometric curve skeleton alone (no model)."),
        click.option("--template", type=click.Choice(TEMPLATES), default="none", show_default=True,
                     help="mixamo: Mixamo's humanoid skeleton (mixamorig:Hips, ...), placed by the landmark model; "
                          "auto: that on a humanoid, else the generated skeleton."),
    ]
    for option in reversed(options):  # click lists options in the order their decorators are written
        command = option(command)
    return command
