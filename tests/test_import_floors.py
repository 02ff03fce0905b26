"""The import graph of ``uvrsab_gcs`` keeps the house plan's floors (shared/DESIGN.md): no circle
of files, and the ground floor (the nouns: site, camera, geo, dataset, the stage API, the typed
artefacts, errors ...) imports nothing above it, nor ``missions``, ``simlogs`` or a plugin.

Every import counts, a function-level one too (it is an arrow all the same, only a later one).
Read from the source with ``ast``: nothing is imported to draw the graph. Run as a script
(``python tests/test_import_floors.py``) it prints the circles and the upward arrows.
"""

from __future__ import annotations

import ast
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "uvrsab_gcs"

# the ground floor: modules (or packages, with everything inside) that stand on nothing above them
GROUND = (
    "uvrsab_gcs.artefacts", "uvrsab_gcs.camera", "uvrsab_gcs.camera_pose", "uvrsab_gcs.dataset",
    "uvrsab_gcs.errors", "uvrsab_gcs.files", "uvrsab_gcs.geo", "uvrsab_gcs.image_masks", "uvrsab_gcs.models",
    "uvrsab_gcs.osm", "uvrsab_gcs.overlay_legend", "uvrsab_gcs.point_cloud", "uvrsab_gcs.rotations",
    "uvrsab_gcs.segmentation", "uvrsab_gcs.settings_fields", "uvrsab_gcs.similarity", "uvrsab_gcs.site",
    "uvrsab_gcs.stages", "uvrsab_gcs.telemetry", "uvrsab_gcs.undistort", "uvrsab_gcs.velocity_track",
)
# the floors above, each a package or a module of its own: the link, ingest, the report, batch, the
# pipeline, the commands and CLI, the TUI (and the tools the commands call: calibrate, roof_tools)
UPPER = (
    "uvrsab_gcs.batch", "uvrsab_gcs.calibrate", "uvrsab_gcs.cli", "uvrsab_gcs.commands", "uvrsab_gcs.ingest",
    "uvrsab_gcs.link", "uvrsab_gcs.pipeline", "uvrsab_gcs.report", "uvrsab_gcs.roof_tools", "uvrsab_gcs.tui",
)
# the rooms above the ground floor (DESIGN.md: missions, simlogs and plugins stand on it)
UPPER_ROOMS = ("missions", "simlogs", "plugins")


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def package_modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted((ROOT / PACKAGE).rglob("*.py"))}


def _absolute(module: str, path: Path, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    base = package[: len(package) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(module: str, path: Path, known: set[str]) -> set[str]:
    """The modules ``module`` imports (anywhere in the file): a project module when it is one of
    ``known``, else the top-level name (``missions``, ``numpy`` ...)."""
    out: set[str] = set()

    def add(name: str) -> None:
        while name and name not in known and "." in name:
            name = name.rsplit(".", 1)[0]
        if name in known or name.split(".")[0] != PACKAGE:
            out.add(name if name in known else name.split(".")[0])

    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            target = _absolute(module, path, node)
            for alias in node.names:  # ``from . import x`` and ``from .pkg import mod`` name modules
                if f"{target}.{alias.name}" in known:
                    add(f"{target}.{alias.name}")
                else:
                    add(target)
    out.discard(module)
    return out


def import_graph() -> dict[str, set[str]]:
    mods = package_modules()
    known = set(mods)
    return {m: imports_of(m, p, known) for m, p in mods.items()}


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected groups of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                out.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def on_ground(module: str) -> bool:
    return any(module == g or module.startswith(g + ".") for g in GROUND)


def upward_arrows(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    """(ground-floor module, what it imports above it)."""
    out = []
    for m, targets in sorted(graph.items()):
        if not on_ground(m):
            continue
        for t in sorted(targets):
            if t in UPPER_ROOMS or (t.startswith(PACKAGE + ".") and not on_ground(t)):
                out.append((m, t))
    return out


def test_no_circle_of_files_in_uvrsab_gcs():
    found = circles(import_graph())
    assert found == [], "import circles: " + "; ".join(" <-> ".join(c) for c in found)


def test_the_ground_floor_imports_nothing_above_it():
    arrows = upward_arrows(import_graph())
    assert arrows == [], "upward imports: " + "; ".join(f"{a} -> {b}" for a, b in arrows)


def test_every_ground_floor_name_is_a_module():
    mods = package_modules()
    assert [g for g in GROUND + UPPER if g not in mods] == []


def test_every_module_has_its_floor():
    """A new module says where it stands (GROUND or UPPER), so that the check above covers it."""
    loose = [m for m in package_modules() if m != PACKAGE and not on_ground(m)
             and not any(m == u or m.startswith(u + ".") for u in UPPER)]
    assert loose == [], f"modules on no floor: {loose}"


def test_the_demo_site_is_resolved_where_a_command_asks_for_it(tmp_path, monkeypatch):
    """The ground floor's ``load_site`` reads files only; the commands' site argument takes
    ``demo`` for the built-in site (``simlogs.demo_site``), and a file of that name wins."""
    import pytest

    from simlogs.demo_site import demo_site_geojson, load_site_or_demo
    from uvrsab_gcs.errors import UserError
    from uvrsab_gcs.site import load_site

    monkeypatch.chdir(tmp_path)
    with pytest.raises(UserError, match="site file not found"):
        load_site("demo")
    site = load_site_or_demo("demo")
    assert site.source == "built-in demo site" and {"A", "B", "C"} <= set(site.buildings)
    gj = demo_site_geojson()
    gj["features"] = [f for f in gj["features"] if f["properties"].get("name") == "A"]
    (tmp_path / "demo").write_text(json.dumps(gj))
    assert set(load_site_or_demo("demo").buildings) == {"A"}


def test_the_checker_sees_a_function_level_import_and_a_circle(tmp_path):
    """The checker itself on two files that import each other, one inside a function."""
    pkg = tmp_path / PACKAGE
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .b import g\n")
    (pkg / "b.py").write_text("def g():\n    from . import a\n    import simlogs.x\n")
    files = {"uvrsab_gcs": pkg / "__init__.py", "uvrsab_gcs.a": pkg / "a.py", "uvrsab_gcs.b": pkg / "b.py"}
    known = set(files)
    rel = {m: imports_of(m, p, known) for m, p in files.items()}
    assert rel["uvrsab_gcs.b"] == {"uvrsab_gcs.a", "simlogs"}
    assert circles(rel) == [["uvrsab_gcs.a", "uvrsab_gcs.b"]]


if __name__ == "__main__":
    g = import_graph()
    for c in circles(g):
        print("circle:", " <-> ".join(c))
    for a, b in upward_arrows(g):
        print("up:", a, "->", b)
