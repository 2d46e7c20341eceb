"""Grasp-rectangle geometry: the exact and the raster IoU, matching, reprojection.

- :mod:`~sgcli.geometry.exact_iou`: exact rotated-rectangle IoU (polygon clipping).
- :mod:`~sgcli.geometry.raster`: GG-CNN's pixel-counting IoU and its rasteriser.
- :mod:`~sgcli.geometry.matching`: A_semGR's and A_sem's rules (angles, matches, containment).
- :mod:`~sgcli.geometry.camera`: pixel grasps to the camera frame, the table plane, grasp depth, openings in mm.

Rectangles are ``(x, y, theta, w, h)`` as :mod:`sgcli.structures.rectangles`
defines them; IoUs, angles and camera-frame values come back as float64,
pixel counts as int64.

This package imports nothing of sgcli but ``sgcli.errors`` and
``sgcli.structures``; every other package may import it.
"""
