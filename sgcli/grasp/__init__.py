"""Ground-truth heatmaps, the three grasp heads, their training and decoding.

Rectangle geometry (IoU, matching, reprojection) lives in :mod:`sgcli.geometry`.
"""
