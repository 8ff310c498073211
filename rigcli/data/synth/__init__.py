"""Procedural rigged models: bodies grown around skeletons, so the ground truth is exact by construction."""
