"""The package's layout holds: the import direction between subpackages, and no circles.

Imports are read with ``ast`` from every module of ``teac_np/`` (those inside functions
included: a lazy import is still a dependency), so the test needs no import side effects.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "teac_np"
# What each subpackage may import from teac_np, besides itself and the package's __init__.
ALLOWED = {
    "core": set(),
    "theory": {"core"},
    "training": {"core"},
    "ppo": {"core", "training"},
    "checks": {"core", "training", "ppo"},
    "bench": {"core", "training", "ppo"},
    "analysis": {"core", "training", "theory"},
}


def module_names(package=PACKAGE):
    """Dotted names of every module under ``package``: ``teac_np.core.agent``, ..."""
    names = {}
    for path in package.rglob("*.py"):
        parts = path.relative_to(package.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        names[".".join(parts)] = path
    return names


def imports_of(path, modules):
    """The ``teac_np`` modules a file imports (``from pkg import module`` names the module)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "teac_np"}
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("teac_np"):
            for alias in node.names:
                sub = f"{node.module}.{alias.name}"
                found.add(sub if sub in modules else node.module)
    return found


def import_graph(package=PACKAGE):
    modules = module_names(package)
    return {name: imports_of(path, modules) - {name} for name, path in modules.items()}


def subpackage(module):
    parts = module.split(".")
    return parts[1] if len(parts) > 2 else None  # teac_np.cli and teac_np itself: none


def direction_violations(graph):
    """``(importer, imported)`` pairs that go against :data:`ALLOWED`."""
    bad = []
    for importer, targets in graph.items():
        own = subpackage(importer)
        if own is None:
            continue
        for target in targets:
            other = subpackage(target)
            if other is not None and other != own and other not in ALLOWED[own]:
                bad.append((importer, target))
    return sorted(bad)


def find_cycle(graph):
    """One import circle as a list of modules ``[a, b, ..., a]``, or None."""
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                cycle = visit(nxt)
                if cycle:
                    return cycle
        stack.pop()
        state[node] = "done"
        return None

    for node in sorted(graph):
        if node not in state:
            cycle = visit(node)
            if cycle:
                return cycle
    return None


def test_every_subpackage_has_an_import_rule():
    subpackages = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    assert subpackages == set(ALLOWED)


def test_core_imports_nothing_outside_core():
    graph = import_graph()
    outside = [(m, t) for m, targets in graph.items() if subpackage(m) == "core"
               for t in targets if subpackage(t) != "core" and t != "teac_np"]
    assert not outside, f"core imports outside core: {outside}"


def test_subpackages_import_only_in_the_allowed_direction():
    bad = direction_violations(import_graph())
    assert not bad, f"imports against the layout: {bad}"


def test_no_module_imports_in_a_circle():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import circle: " + " -> ".join(cycle)


def test_the_graph_sees_imports_inside_functions():
    graph = import_graph()
    assert "teac_np.checks.report" in graph["teac_np.cli"]  # imported inside cmd_gradcheck
    assert "teac_np.core.distributions" in graph["teac_np.core.agent"]  # `from core import`


# --- the speed story in one place -----------------------------------------------------------

PERFORMANCE = ROOT / "derivations" / "performance.md"
CITATION = re.compile(r'performance\.md, "([^"]+)"', re.IGNORECASE)
TIMING = re.compile(r"\d\s*(?:ms|µs)\b|faster|slower|times as (?:much|fast)|speed", re.IGNORECASE)


def test_every_performance_citation_names_a_section_of_the_page():
    headings = [ln[3:].lower() for ln in PERFORMANCE.read_text().splitlines()
                if ln.startswith("## ")]
    cited = {" ".join(m.split()) for path in PACKAGE.rglob("*.py")
             for m in CITATION.findall(path.read_text())}  # a citation may wrap a line
    assert cited, "no code cites derivations/performance.md"
    missing = sorted(c for c in cited if not any(c.lower() in h for h in headings))
    assert not missing, f"performance.md has no section for {missing}"


def test_the_maths_docstrings_carry_no_timings():
    """Timings and "N times faster" live in performance.md (and the benchmark), not in core."""
    found = []
    for path in (PACKAGE / "core").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef)):
                doc = ast.get_docstring(node) or ""
                found += [f"{path.name}: {m}" for m in TIMING.findall(doc)]
    assert not found, found


# --- the docs list every module -------------------------------------------------------------

README = ROOT / "README.md"


def modules_on_disk():
    """``teac_np/.../name.py`` of every module but the packages' ``__init__.py``."""
    return {p.relative_to(ROOT).as_posix() for p in PACKAGE.rglob("*.py")
            if p.name != "__init__.py"}


CODE_PAGE = ROOT / "docs" / "code.md"


def table_paths(text, heading=None):
    """The backticked paths in the first column of a Markdown table's rows (of the section
    under ``heading`` when given)."""
    if heading is not None:
        text = text.split(heading, 1)[1].split("\n## ", 1)[0]
    rows = [ln for ln in text.splitlines() if ln.startswith("| `")]
    return {p for row in rows for p in re.findall(r"`([^`]+)`", row.split("|")[1])}


def test_readme_what_is_where_lists_every_package_and_only_real_paths():
    """The README's short table: every subpackage (as ``teac_np/NAME/``) and top-level
    module of the package, and every other top-level directory the project keeps."""
    listed = table_paths(README.read_text(), "## What is where")
    wanted = {f"{p.parent.relative_to(ROOT).as_posix()}/" if p.parent != PACKAGE
              else p.relative_to(ROOT).as_posix() for p in map(ROOT.joinpath, modules_on_disk())}
    wanted |= {"derivations/", "notebooks/", "results/", "docs/", "tests/", "scripts/"}
    missing = sorted(wanted - listed)
    assert not missing, f"README's What is where misses {missing}"
    absent = sorted(p for p in listed if not (ROOT / p.rstrip("/")).exists())
    assert not absent, f"README's What is where lists paths that do not exist: {absent}"


def test_code_page_lists_every_module_and_only_real_paths():
    listed = table_paths(CODE_PAGE.read_text())
    missing = sorted(modules_on_disk() - listed)
    assert not missing, f"docs/code.md misses {missing}"
    absent = sorted(p for p in listed if not (ROOT / p.rstrip("/")).exists())
    assert not absent, f"docs/code.md lists paths that do not exist: {absent}"


def test_package_docstring_names_every_module():
    import teac_np

    dotted = {p[len("teac_np/"):-len(".py")].replace("/", ".") for p in modules_on_disk()}
    missing = sorted(m for m in dotted if f"``{m}``" not in teac_np.__doc__)
    assert not missing, f"teac_np's docstring does not name {missing}"


def _answer(text, root_prefix):
    """The paragraph under a page's "## Does TEAC beat SAC?", with its links made relative
    to the repository's root."""
    body = text.split("## Does TEAC beat SAC?\n", 1)[1].split("\n## ", 1)[0].strip()
    return body.replace(f"]({root_prefix}", "](")


def test_readme_and_site_landing_page_give_one_answer_in_three_lines():
    """The README's answer to the paper's question and the site's landing page's are the
    same words, three lines long.
    Bug caught: one copy rewritten from new runs while the other keeps the old numbers."""
    readme = _answer(README.read_text(), "")
    landing = _answer((ROOT / "docs" / "index.md").read_text(), "../")
    assert readme == landing, "README.md and docs/index.md answer 'Does TEAC beat SAC?' apart"
    assert len(readme.splitlines()) == 3, readme
