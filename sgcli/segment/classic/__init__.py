"""``classic``: the embedded default segmentator, geometry and colour without learned weights.

Every later stage needs candidate masks; SAM needs a checkpoint and, to be
practical, a GPU. This backend proposes masks from the RGB-D frame alone, so
the whole pipeline runs on the synthetic dataset (and on real tabletop frames)
on a CPU, with the same :class:`~sgcli.segment.base.Proposals` record and the
same paper filter (``sgcli.segment.candidate_filter``) after it.

RGB-D path (a frame with enough valid depth):

1. **Support plane** (``plane``): a seeded RANSAC plane fit on the
   back-projected depth, refined by least squares; in a tabletop frame, the
   table. Heights are measured from it.
2. **Objects** (``rgbd``): the connected regions standing more than
   ``min_height_m`` above the plane, cut at depth discontinuities and grown
   into the invalid-depth pixels and low rims at their edges (and, for small
   objects, into plane-band pixels of their colour, then cut again by colour
   with GrabCut seeded by the region); interiors enclosed by a rim (a cup's)
   filled.
3. **Splitting touching objects** (``split``), recursively, height first
   (valleys and steps of the height field), then by colour only on clear
   evidence; when unsure a region stays whole. Parts meeting on one smooth
   depth surface are also proposed joined.
4. **Proposals** (``rgbd``, ``candidates``): the plane's inlier pixels (the
   largest proposal, so the filter removes it), one mask per object region and
   lower-scored alternatives (multi-granularity), deduplicated, capped and
   encoded with soft-mask heatmaps.

Colour-only path (``colour``; no depth, e.g. OCID, or depth mostly invalid):
watershed superpixels, the table as the largest set of similar neighbouring
superpixels, and the regions of a bottom-up colour merge hierarchy off it
(on-table regions of the filter's size first in the proposal budget).

Modules: ``config`` (:class:`ClassicConfig`), ``regions`` (shared mask and
colour helpers), ``plane``, ``rgbd``, ``split``, ``colour``, ``candidates``
and ``segmentator`` (:class:`ClassicSegmentator`, which picks the path).
Everything is vectorised numpy/OpenCV/scipy and deterministic for a seed.
"""

from sgcli.segment.classic.config import REFERENCE_SIDE, ClassicConfig
from sgcli.segment.classic.plane import fit_plane
from sgcli.segment.classic.segmentator import ClassicSegmentator

__all__ = ["REFERENCE_SIDE", "ClassicConfig", "ClassicSegmentator", "fit_plane"]
