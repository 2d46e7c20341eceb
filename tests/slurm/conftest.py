"""The SLURM tests need root and a local cluster: `make test-slurm` selects them (SGCLI_TEST_SLURM=1).

They are deselected from a plain `pytest` run; selected, a cluster that does not come up
fails them (the fixture raises), it never skips them.
"""

from __future__ import annotations

import os

import pytest

from tests.slurm.localcluster import LocalCluster


def pytest_collection_modifyitems(config, items):
    if os.environ.get("SGCLI_TEST_SLURM") == "1":
        return
    here = os.path.dirname(__file__)
    chosen = [i for i in items if not str(i.path).startswith(here)]
    dropped = [i for i in items if str(i.path).startswith(here)]
    if dropped:
        config.hook.pytest_deselected(items=dropped)
        items[:] = chosen


@pytest.fixture(scope="session")
def slurm_cluster(tmp_path_factory):
    """munged + slurmctld + slurmd on localhost, stopped after the tests (only the pids it started)."""
    cluster = LocalCluster(tmp_path_factory.mktemp("slurm-cluster")).start()
    try:
        yield cluster
    finally:
        cluster.stop()
