"""The records every stage shares, and the conventions they follow.

- :mod:`~sgcli.structures.frame`: ``Frame`` (one RGB-D frame with labels) and ``Grasps``.
- :mod:`~sgcli.structures.proposals`: ``Proposals`` (candidate masks of a frame) and the heatmap quantiser.
- :mod:`~sgcli.structures.supports`: ``SupportRef`` (an instance in a dataset) and ``SupportPicture`` (a user's picture and mask).
- :mod:`~sgcli.structures.episodes`: ``Episode`` and ``EpisodeResults`` (the classifier's choices).
- :mod:`~sgcli.structures.rle`: COCO run-length encoding, the one mask format.
- :mod:`~sgcli.structures.rectangles`: the grasp-rectangle conventions and every conversion between them.

This package imports nothing of sgcli but ``sgcli.errors``; every other package may import it.
"""
