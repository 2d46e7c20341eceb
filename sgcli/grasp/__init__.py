"""Grasp geometry, ground-truth heatmaps, heads and decoding."""
