"""pyproject.toml declares exactly what the package imports, and the dev extra what the tests and
benchmarks import beyond it (issue 17: a declared-but-unused tqdm, a test-only shapely)."""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")  # Python 3.11+

REPO = Path(__file__).resolve().parents[1]

#: import name -> distribution name, where they differ
DISTRIBUTION = {
    "cv2": "opencv-python-headless",
    "PIL": "pillow",
    "segment_anything": "segment-anything",
    "skimage": "scikit-image",
    "mobile_sam": "mobilesam-mirror",
}
#: extras of optional backends: each is imported lazily by its one sgcli module
BACKEND_EXTRAS = ("sam2", "mobile-sam")
#: declared for the developer's tools, never imported
TOOLS = {"ruff"}


def imported(folder: Path) -> set[str]:
    """Distributions of the absolute, third-party imports of every .py file under ``folder``."""
    names = set()
    for path in folder.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    third_party = names - set(sys.stdlib_module_names) - {"sgcli", "tests", "benchmarks", "__future__"}
    return {DISTRIBUTION.get(n, n) for n in third_party}


def declared(requirements: list[str]) -> set[str]:
    return {re.match(r"[A-Za-z0-9_.-]+", r).group(0).lower() for r in requirements}


def backend_extras(project: dict) -> set[str]:
    return {d for extra in BACKEND_EXTRAS for d in declared(project["optional-dependencies"][extra])}


def test_the_package_declares_what_it_imports_and_nothing_else():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    uses = imported(REPO / "sgcli")
    deps = declared(project["dependencies"])
    extras = backend_extras(project)
    assert uses - deps - extras == set(), "imported by sgcli/ but not in [project] dependencies or a backend extra"
    assert deps - uses == set(), "in [project] dependencies but not imported by sgcli/"
    assert extras - uses == set(), "in a backend extra but not imported by sgcli/"
    assert not extras & deps, "in both lists"


def test_the_dev_extra_holds_what_tests_and_benchmarks_import_beyond_that():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    deps = declared(project["dependencies"])
    dev = declared(project["optional-dependencies"]["dev"])
    uses = imported(REPO / "tests") | imported(REPO / "benchmarks")
    assert uses - deps - dev - backend_extras(project) == set(), "imported by tests/ or benchmarks/ but declared nowhere"
    assert dev - uses - TOOLS == set(), "in the dev extra but imported by no test or benchmark"
    assert not dev & deps, "in both lists"
