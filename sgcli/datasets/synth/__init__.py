"""Procedural RGB-D tabletop scenes written in the exact GraspNet-1B layout.

This is the embedded default dataset: every later stage (the classical RGB-D
segmentator, the handcrafted few-shot embedder, the grasp-quality heads) can
run on it without downloading anything, and the project's GraspNet reader
serves it unchanged (``scenes/scene_%04d/kinect/{rgb,depth,label,meta,rect}``
plus ``object_id_list.txt``, ``splits.json`` and a ``SYNTH.json`` marker).

What a frame shows, and why:

- **Camera and table.** A pinhole camera with the Kinect intrinsics of
  GraspNet-1B scaled to the chosen size looks at a tilted table plane
  0.45-0.65 m away (the real GraspNet Kinect frame in ``shared/realdata`` has
  its table at 0.40-0.56 m), so the table depth varies smoothly across the
  image. The table is wood, cloth (gingham) or laminate, with noise; beyond
  its far edge (and sometimes a side edge) a floor 0.6-0.8 m lower shows,
  farther away and differently coloured.
- **Objects.** Classes are shape families (box, cylinder, dome, bar; and, for
  novel classes only, triangular prism, ring, L-block; with ``families="parts"``
  or ``"mixed"`` also objects with parts: mug, bottle, tool, bowl, and novel
  T-block, pan, cup) with real sizes of about 3-14 cm, a base colour, a texture pattern (plain, stripes, checker, dots,
  gradient, rings, speckle) and a gloss. Each scene instance is scaled by up to
  +-20 % and tinted. The scene is a height field over the table that is *ray
  cast* from the camera (not just pasted footprints): tall objects lean away
  from the camera, show their side walls and occlude what lies behind them;
  footprints never intersect. Each object keeps at least 60 % of its
  unoccluded silhouette visible, inside the table and the image.
- **Appearance.** Lambert plus specular shading from normals of the rendered
  depth, soft cast and contact shadows, per-frame exposure and white balance,
  vignetting, a slight blur and sensor noise: recognising a class takes its
  colour, shape and texture together, not matching pixel values.
- **Depth.** uint16 millimetres with Gaussian noise growing with distance
  squared, and zeros where a Kinect has none: depth edges, the emitter's
  shadow beside objects, dark or specular spots, random blobs and a ragged
  band at one image side.
- **Labels.** ``label`` holds object id + 1 on visible pixels; ``meta`` the
  visible objects, their poses, the intrinsics and ``factor_depth`` 1000;
  ``rect`` antipodal planar grasps across each object's footprint (across the
  short axis of elongated shapes, through the centre of round ones, across the
  wall of a ring), scored higher near the centre, opened until both jaws clear
  the object's silhouette as the camera sees it plus ``jaw_clearance_m`` on
  each side, and kept only where their centre pixel is on the object's visible
  label, the opening fits ``max_opening`` and no jaw lands on another object.
  With ``grasp_labels="analytic"`` they are found by analysis instead: friction
  cones at the contacts of top-down grasps, scored 1.1 - mu as GraspNet scores
  them, with a Franka-sized gripper that must not collide (``analytic``).
- **Splits.** Train classes appear in the first half of the scenes; the test
  scenes mix train ("seen"), "similar" (a train class's shape in another colour
  and texture) and "novel" (a shape family no train class has) classes, each in
  at least two scenes of its split where the scene count allows. ``splits.json``
  defines train / seen / similar / novel and the 4-fold ``10i``.

Everything is drawn from ``numpy.random.default_rng`` seeded with
``[seed, stream, scene, frame]``: the same seed writes identical arrays.

The package's modules, in the order a dataset is made:

- :mod:`~sgcli.datasets.synth.config`: ``SynthConfig``, its validation, ``parse_size``,
  ``intrinsics`` and the seed streams.
- :mod:`~sgcli.datasets.synth.shapes`: ``Shape`` (the solids) and the random shape of a family.
- :mod:`~sgcli.datasets.synth.classes`: ``ClassDef``, ``make_classes``, looks and albedo.
- :mod:`~sgcli.datasets.synth.scenes`: ``compose_scenes`` (which classes each scene shows).
- :mod:`~sgcli.datasets.synth.geometry`: a scene's camera, table and background.
- :mod:`~sgcli.datasets.synth.objects`: instances, ray casting one object, placing them.
- :mod:`~sgcli.datasets.synth.grasps`: the ``rect`` grasp rows of a placed object (family rule).
- :mod:`~sgcli.datasets.synth.analytic`: grasp labels by analysis, the gripper model.
- :mod:`~sgcli.datasets.synth.frame`: one frame (shading, sensor depth, labels, grasps).
- :mod:`~sgcli.datasets.synth.writer`: ``generate_synthetic``, the GraspNet-1B layout on disk.
"""

from __future__ import annotations

from sgcli.datasets.synth.analytic import FRANKA, AnalyticGrasps, Gripper, analyse
from sgcli.datasets.synth.classes import (
    FAMILY_SETS,
    NOVEL_FAMILIES,
    PART_NOVEL_FAMILIES,
    PART_TRAIN_FAMILIES,
    PATTERNS,
    TRAIN_FAMILIES,
    ClassDef,
    make_classes,
)
from sgcli.datasets.synth.config import (
    FAMILIES,
    GRASP_LABELS,
    MAX_CLASSES,
    MIN_SIDE,
    KINECT_1280x720,
    SynthConfig,
    intrinsics,
    parse_size,
)
from sgcli.datasets.synth.geometry import TABLE_KINDS
from sgcli.datasets.synth.scenes import compose_scenes
from sgcli.datasets.synth.shapes import Shape
from sgcli.datasets.synth.writer import CAMERA, MARKER, SynthSummary, generate_synthetic

__all__ = [
    "CAMERA",
    "FAMILIES",
    "FAMILY_SETS",
    "FRANKA",
    "GRASP_LABELS",
    "KINECT_1280x720",
    "MARKER",
    "MAX_CLASSES",
    "MIN_SIDE",
    "NOVEL_FAMILIES",
    "PART_NOVEL_FAMILIES",
    "PART_TRAIN_FAMILIES",
    "PATTERNS",
    "TABLE_KINDS",
    "TRAIN_FAMILIES",
    "AnalyticGrasps",
    "ClassDef",
    "Gripper",
    "Shape",
    "SynthConfig",
    "SynthSummary",
    "analyse",
    "compose_scenes",
    "generate_synthetic",
    "intrinsics",
    "make_classes",
    "parse_size",
]
