"""Scores for predicted rigs against artist-made ones, as the paper reports them."""
