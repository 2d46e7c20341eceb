"""The dataset interface every reader implements, and the dataset registry.

A reader lists frames without reading any image (:meth:`Dataset.frame_refs`),
loads one frame on demand (:meth:`Dataset.load`) and reads just the instance
labels of a frame for indexing (:meth:`Dataset.read_instances`). A new dataset
is one module and one line in ``sgcli.datasets.registry.DATASETS``.
"""

from __future__ import annotations

import hashlib
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path

from sgcli.errors import ConfigError
from sgcli.store.sources import FrameSources
from sgcli.structures.frame import Frame

#: the parts of a frame's files each cache is computed from (``Dataset.frame_files``)
IMAGE_FILES = ("image",)  # candidates, candidate embeddings
SUPPORT_FILES = ("image", "masks")  # support embeddings
LABEL_FILES = ("masks", "grasps")  # the instance index


@dataclass(frozen=True)
class FrameRef:
    """A frame in the index: its key and the scene it belongs to.

    ``scene`` groups frames that show the same physical objects (a GraspNet
    scene, an OCID sequence): supports are never taken from the query's scene.
    """

    key: str
    scene: str


@dataclass(frozen=True)
class SplitSpec:
    """Which frames and classes a split covers.

    Attributes:
        scenes: the scenes whose frames belong to the split (None = all).
        classes: the classes episodes are sampled for (None = all present).
        frames: explicit frame keys (OCID's data_split lists), or None.
    """

    scenes: tuple[str, ...] | None = None
    classes: tuple[int, ...] | None = None
    frames: tuple[str, ...] | None = None


@dataclass(frozen=True)
class InstanceInfo:
    """What the episode sampler needs of one labelled instance of a frame."""

    instance_id: int
    class_id: int
    area: int  # pixels
    n_grasps: int


@dataclass(frozen=True)
class FrameLabels:
    """The labelled instances of one frame and the frame's size in pixels."""

    height: int
    width: int
    instances: tuple[InstanceInfo, ...]


@dataclass(frozen=True)
class EpisodeProtocol:
    """How episodes are drawn for a split.

    Attributes:
        min_area: fraction of the frame a query class and a support instance
            must cover; the default is PFENet's 2*32*32 pixels of a 1280x720
            GraspNet frame, so it scales with the image size.
        enumerate_pairs: one episode per usable (query, class) pair instead of
            ``n`` sampled ones.
        require_grasps: skip pairs where an instance of the class has no grasps.
        support_mode: ``other-image`` or ``same-image``.
    """

    min_area: float = 2 * 32 * 32 / (1280 * 720)
    enumerate_pairs: bool = False
    require_grasps: bool = False
    support_mode: str = "other-image"


class Dataset(ABC):
    """A dataset on disk: frames, splits and per-instance labels."""

    name: str = ""
    #: split names this reader understands (``--split``)
    split_names: tuple[str, ...] = ()
    #: splits that take ``--fold``, with the number of folds
    folded_splits: dict[str, int] = {}
    #: cameras the dataset was recorded with (``--camera``); empty when there is one
    cameras: tuple[str, ...] = ()
    #: the camera this reader reads (one of ``cameras``), None for a one-camera dataset;
    #: part of every cache name
    camera: str | None = None
    #: (upper edge of the last grasp-width bin, unit): the labels decide the unit, metric
    #: widths in mm where depth and intrinsics give them (GraspNet), pixels otherwise (OCID)
    grasp_width_range: tuple[float, str] = (150.0, "mm")

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    @abstractmethod
    def frame_refs(self, split: str | None = None, fold: int | None = None) -> list[FrameRef]:
        """The frames of a split (all frames when ``split`` is None), reading no image."""

    @abstractmethod
    def split_spec(self, split: str, fold: int | None = None) -> SplitSpec:
        """The scenes and classes of a split."""

    @abstractmethod
    def load(self, key: str) -> Frame:
        """Read one frame with its labels and grasps."""

    @abstractmethod
    def rgb_path(self, key: str) -> Path:
        """The colour image file of a frame (to match files named by other tools)."""

    def frame_files(self, key: str, parts: tuple[str, ...] = ("image",)) -> list[Path]:
        """The files a frame is read from, for the caches' fingerprints (``sgcli.store.sources``).

        Args:
            parts: which of them: ``image`` (colour, depth, intrinsics: what
                ``propose`` and the candidate embeddings read), ``masks`` (the
                instance labels: the support embeddings), ``grasps`` (the
                grasp labels). Optional files are listed whether or not they
                exist (their appearance changes the fingerprint).
        """
        return [self.rgb_path(key)] if "image" in parts else []

    def sources(self, parts: tuple[str, ...] = ("image",)) -> FrameSources:
        """The fingerprints of ``frame_files(key, parts)`` (one object per parts, so a run hashes
        a frame's contents at most once)."""
        cache = self.__dict__.setdefault("_sources", {})
        if parts not in cache:
            cache[parts] = FrameSources(self.root, lambda key: self.frame_files(key, parts))
        return cache[parts]

    @abstractmethod
    def read_instances(self, key: str) -> FrameLabels:
        """The labelled instances of one frame (reads labels and grasps, not rgb or depth)."""

    def labels_config(self) -> dict:
        """Reading options that change the labels (grasp counts, instances): ``{}`` when none.

        The instance index is keyed by them (``sgcli.datasets.index``): OCID's
        ``{"grasp_assignment": ...}``.
        """
        return {}

    def episode_protocol(self, split: str) -> EpisodeProtocol:
        """How episodes of ``split`` are drawn (PFENet-style sampling by default)."""
        return EpisodeProtocol()

    def class_names(self) -> dict[int, str]:
        """Class id -> readable name, where the dataset has names."""
        return {}

    def split_definition(self, split: str, fold: int | None = None) -> dict:
        """The split as it is defined now, as the episodes file records it (``score``) and its
        readers compare (``evaluate``, ``train-heads``): the split's scenes, classes and explicit
        frames (``split_spec``), and the number and a digest of the frame keys it holds, so that
        an edited split file or a scene moved between splits is noticed."""
        spec = self.split_spec(split, fold)
        keys = sorted(r.key for r in self.frame_refs(split, fold))
        return {
            "split": split,
            "fold": fold,
            "scenes": None if spec.scenes is None else list(spec.scenes),
            "classes": None if spec.classes is None else sorted(int(c) for c in spec.classes),
            "frames": len(keys),
            "frames_sha256": hashlib.sha256("\n".join(keys).encode()).hexdigest()[:16],
        }

    def check_split(self, split: str, fold: int | None) -> None:
        """Raise a clear error for an unknown split or a fold it does not take."""
        if split not in self.split_names:
            raise ConfigError(
                f"unknown split {split!r} for {self.name}; choose one of {', '.join(self.split_names)}"
            )
        n_folds = self.folded_splits.get(split)
        if n_folds is None and fold is not None:
            raise ConfigError(f"split {split!r} of {self.name} takes no --fold; drop it")
        if n_folds is not None and (fold is None or not 0 <= fold < n_folds):
            raise ConfigError(f"split {split!r} of {self.name} needs --fold 0..{n_folds - 1}")
