import pytest

from sgcli.cli._console import console, err_console


@pytest.fixture(autouse=True)
def wide_console():
    """Tables as a wide terminal shows them (CliRunner's default of 80 columns folds cells)."""
    before = console.width, err_console.width
    console.width = err_console.width = 200
    yield
    console.width, err_console.width = before
