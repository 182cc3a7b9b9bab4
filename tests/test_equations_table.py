"""derivations/EQUATIONS.md stays true: every code symbol imports, every test exists, and
it links every page of derivations/.

The table has the columns Equation | Meaning | Code symbol | Test. Code symbols and test
names are written in backticks. The same check runs over the "Where it lives" section of
each derivation page listed in PAGES.
"""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TABLE = ROOT / "derivations" / "EQUATIONS.md"
PAGES = ["closed_form_policy.md", "bellman_backup.md", "actor_gradient.md",
         "dual_function.md", "eta_rules.md", "published_code.md", "lemma2.md",
         "ppo_clip.md", "ppo_value_loss.md", "gae.md", "running_normalisers.md"]
REQUIRED = set(range(5, 18)) | set(range(38, 50))
TICKED = re.compile(r"`([^`]+)`")


def table_rows():
    """The body rows of the table, as dicts keyed by the header cells."""
    lines = [ln.strip() for ln in TABLE.read_text().splitlines() if ln.strip().startswith("|")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    assert header == ["Equation", "Meaning", "Code symbol", "Test"], header
    return [dict(zip(header, (c.strip() for c in ln.strip("|").split("|")), strict=True))
            for ln in lines[2:]]


def defined_tests():
    """Names of every ``test_*`` function defined at module level in tests/."""
    names = set()
    for path in (ROOT / "tests").glob("test_*.py"):
        tree = ast.parse(path.read_text())
        names |= {n.name for n in tree.body
                  if isinstance(n, ast.FunctionDef) and n.name.startswith("test_")}
    return names


def equation_numbers(cell):
    """{5, 6, 7} from "Eq. 5-7"; {14, 18, 34, 35} from "Eq. 14, 18, 34-35"."""
    numbers = set()
    for lo, hi in re.findall(r"(\d+)(?:\s*-\s*(\d+))?", cell):
        numbers |= set(range(int(lo), int(hi or lo) + 1))
    return numbers


def resolve(symbol):
    """Import the longest module prefix of a dotted name, then walk its attributes."""
    parts = symbol.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attr in parts[cut:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(symbol)


def symbols_in(cell):
    return [s for s in TICKED.findall(cell) if s.startswith("teac_np.")]


def named_tests(cell):
    return [s for s in TICKED.findall(cell) if s.startswith("test_")]


def test_table_covers_eq5_to_17_and_38_to_49():
    covered = set().union(*(equation_numbers(row["Equation"]) for row in table_rows()))
    assert REQUIRED <= covered, f"missing equations: {sorted(REQUIRED - covered)}"


def test_every_row_has_a_symbol_and_a_test():
    for row in table_rows():
        assert symbols_in(row["Code symbol"]), row["Equation"]
        assert named_tests(row["Test"]), row["Equation"]


def test_every_code_symbol_resolves():
    for row in table_rows():
        for symbol in symbols_in(row["Code symbol"]):
            resolve(symbol)  # raises ImportError / AttributeError naming what is missing


def test_every_named_test_exists():
    known = defined_tests()
    missing = [t for row in table_rows() for t in named_tests(row["Test"]) if t not in known]
    assert not missing, f"tests named in EQUATIONS.md but not defined: {missing}"


def test_each_equation_row_has_a_test_carrying_its_number():
    for row in table_rows():
        numbers = equation_numbers(row["Equation"])
        if not numbers:
            continue  # the published-code row
        names = " ".join(named_tests(row["Test"])).replace("_to_eq", "-")  # eq40_to_eq49
        carried = equation_numbers(" ".join(re.findall(r"eq(\d+(?:-\d+)?)", names)))
        assert numbers & carried, f"no test of row {row['Equation']} names its equation"


@pytest.mark.parametrize("page", PAGES)
def test_derivation_page_where_it_lives_is_true(page):
    text = (ROOT / "derivations" / page).read_text()
    assert "## Where it lives" in text, page
    section = text.split("## Where it lives", 1)[1]
    symbols, tests = symbols_in(section), named_tests(section)
    assert symbols and tests, page
    for symbol in symbols:
        resolve(symbol)
    missing = sorted(set(tests) - defined_tests())
    assert not missing, f"{page} names undefined tests: {missing}"


def test_every_test_path_cited_in_the_derivations_exists():
    """References of the form ``tests/FILE.py::NAME`` in derivations/*.md name real tests."""
    root = Path(__file__).resolve().parents[1]
    missing = []
    for page in sorted((root / "derivations").glob("*.md")):
        for file, name in re.findall(r"tests/(\w+\.py)::(\w+)", page.read_text()):
            path = root / "tests" / file
            names = ({n.name for n in ast.walk(ast.parse(path.read_text()))
                      if isinstance(n, ast.FunctionDef)} if path.exists() else set())
            if name not in names:
                missing.append(f"{page.name}: tests/{file}::{name}")
    assert not missing, "cited tests that do not exist:\n" + "\n".join(missing)


def test_every_derivation_page_is_linked_from_the_map():
    """A page under derivations/ that EQUATIONS.md does not link is reachable on the site
    only through the navigation's list of every page, and in the repository not at all."""
    linked = set(re.findall(r"\]\(([\w-]+\.md)(?:#[^)]*)?\)", TABLE.read_text()))
    pages = {p.name for p in TABLE.parent.glob("*.md")} - {TABLE.name}
    unlinked = sorted(pages - linked)
    assert not unlinked, f"derivation pages EQUATIONS.md links nowhere: {unlinked}"


def test_code_symbols_are_the_running_code_not_a_copy_in_the_checks():
    """A row cites the code that trains (the agent, the losses), never a replica of it under
    ``teac_np.checks``; only the registries of checks (the Eq. 40-49 and PPO Eq. 6-12 rows)
    live there."""
    for row in table_rows():
        for symbol in symbols_in(row["Code symbol"]):
            if symbol.startswith("teac_np.checks."):
                assert symbol in ("teac_np.checks.loss_checks.LOSS_CHECKS",
                                  "teac_np.checks.ppo_checks.PPO_CHECKS"), (row["Equation"],
                                                                            symbol)
