"""Preprocessing: the unit cube frame, a watertight coarse remesh, and surface points with normals."""

from rigcli.preprocess.normalize import UnitCube
from rigcli.preprocess.remesh import sdf_remesh, solid_voxels
from rigcli.preprocess.sample import prepare_points, sample_surface_points

__all__ = ["UnitCube", "sdf_remesh", "solid_voxels", "sample_surface_points", "prepare_points"]
