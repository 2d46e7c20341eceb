"""The package map of docs/architecture.md, checked against every ``import sgcli...`` in sgcli/.

Function-level (lazy) imports count like module-level ones: a lazy import still ties the
packages together.
"""

from __future__ import annotations

import ast
from pathlib import Path

import sgcli

FOUNDATION = {"errors", "_registry", "device", "structures", "geometry", "store"}
DOMAIN = {"datasets", "segment", "fewshot", "grasp", "metrics"}

#: package -> the sgcli packages it may import (besides itself)
ALLOWED: dict[str, set[str]] = {
    "__init__": {"pipeline", "support", "structures"},
    "__main__": {"cli"},
    "errors": set(),
    "_registry": {"errors"},
    "device": {"errors"},
    "structures": {"errors"},
    "geometry": {"errors", "structures"},
    "store": {"errors", "structures"},
    # domain packages: the foundation only, never each other
    **{name: FOUNDATION for name in DOMAIN},
    "report": FOUNDATION | DOMAIN,
    "stages": FOUNDATION | DOMAIN | {"report"},
    "pipeline": FOUNDATION | DOMAIN,
    "cluster": FOUNDATION,
    "support": FOUNDATION | DOMAIN | {"pipeline"},
    "cli": FOUNDATION | DOMAIN | {"report", "stages", "pipeline", "support", "cluster"},
}

ROOT = Path(sgcli.__file__).parent


def package_of(path: Path, root: Path = ROOT) -> str:
    return path.relative_to(root).with_suffix("").parts[0]


def imports(root: Path = ROOT) -> list[tuple[Path, int, str, str]]:
    """(file, line, importing package, imported package) of every sgcli import under ``root``."""
    found = []
    for path in sorted(root.rglob("*.py")):
        source = package_of(path, root)
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = []
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                if node.module == "sgcli":
                    names = [f"sgcli.{a.name}" for a in node.names]
                elif node.module.startswith("sgcli."):
                    names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names if a.name.startswith("sgcli.")]
            for name in names:
                target = name.split(".")[1]
                if target != source and target != "__version__":
                    found.append((path, node.lineno, source, target))
    return found


def test_every_package_is_in_the_rule():
    packages = {package_of(p) for p in ROOT.rglob("*.py")}
    assert packages <= set(ALLOWED), sorted(packages - set(ALLOWED))


def violations(root: Path = ROOT) -> list[str]:
    return [
        f"{path.relative_to(root.parent)}:{line}: {source} imports {target}"
        for path, line, source, target in imports(root)
        if target not in ALLOWED.get(source, set())
    ]


def test_imports_follow_the_package_map():
    wrong = violations()
    assert not wrong, "\n".join(wrong)


def test_the_rule_has_no_cycle():
    # A rule without cycles means the code, which follows it, has no package-level cycle.
    state: dict[str, int] = {}

    def visit(name: str, trail: tuple[str, ...]) -> None:
        assert state.get(name) != 1, f"cycle: {' -> '.join(trail + (name,))}"
        if state.get(name) == 2:
            return
        state[name] = 1
        for other in ALLOWED.get(name, ()):
            visit(other, trail + (name,))
        state[name] = 2

    for name in ALLOWED:
        visit(name, ())


def test_the_check_sees_a_wrong_import(tmp_path):
    # The scanner must report what it is meant to catch, lazy imports included.
    root = tmp_path / "sgcli"
    (root / "metrics").mkdir(parents=True)
    (root / "metrics" / "probe.py").write_text(
        "from sgcli.structures import rle\n\ndef f():\n    from sgcli.grasp import heads\n"
    )
    (root / "stages.py").write_text("import sgcli.cli.main\n")
    assert violations(root) == [
        "sgcli/metrics/probe.py:4: metrics imports grasp",
        "sgcli/stages.py:1: stages imports cli",
    ]
