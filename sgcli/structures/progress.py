"""The progress callback every long loop of the library takes (the library never prints).

``progress(done, total)``: ``done`` of ``total`` items are finished; the CLI turns the
calls into a bar in a terminal. Training reports more (``sgcli.grasp.train.TrainProgress``).
"""

from __future__ import annotations

from collections.abc import Callable

Progress = Callable[[int, int], None]
