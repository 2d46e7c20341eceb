"""sgcli: few-shot semantic robot grasping (Show and Grasp), as a command line and a library.

``Pipeline`` and ``load_supports`` are imported lazily so that ``import sgcli``
(and ``sgcli --help``) stays fast.
"""

__version__ = "0.1.0"


def __getattr__(name: str):
    if name in ("Pipeline", "GraspResult"):
        from sgcli import pipeline

        return getattr(pipeline, name)
    if name == "SupportPicture":
        from sgcli.structures.supports import SupportPicture

        return SupportPicture
    if name == "load_supports":
        from sgcli.support import load_supports

        return load_supports
    raise AttributeError(f"module 'sgcli' has no attribute {name!r}")
