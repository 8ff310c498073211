"""Writers for rigged files."""

from rigcli.export.glb import write_glb

__all__ = ["write_glb"]
