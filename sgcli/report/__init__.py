"""Pictures, tables and the HTML report: how a person sees what the stages decided.

- :mod:`~sgcli.report.drawing`: pure drawing with OpenCV (overlays, the episode figure, bar charts); reads and writes nothing.
- :mod:`~sgcli.report.episodes`: one episode loaded from the caches and diagnosed (``sgcli show``).
- :mod:`~sgcli.report.tables`: the results tables, one model rendered as rich, Markdown and HTML.
- :mod:`~sgcli.report.page`: the HTML report of an evaluation (``sgcli evaluate --report``).
"""

from sgcli.report.episodes import (
    EpisodeDetails,
    episode_details,
    episode_row,
    render_episode,
    save_image,
)
from sgcli.report.page import failure_order, write_report

__all__ = [
    "EpisodeDetails",
    "episode_details",
    "episode_row",
    "failure_order",
    "render_episode",
    "save_image",
    "write_report",
]
