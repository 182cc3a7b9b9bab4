"""The course site, opened page by page in a real headless Chromium (Debian's ``chromium``).

The site is built in small mode (``python docs/build.py --small``) into a temporary
directory, or taken from ``TEAC_NP_SITE_DIR`` when that names a finished build, and served
on 127.0.0.1. Every page is opened; every request to another host is blocked and recorded.
Per page: it loads; MathJax typesets as many formulas as its source has, with no error
node; every image decodes; a notebook page shows every figure its notebook saved; every
internal link and ``#anchor`` resolves; nothing is written to the console as an error; in a
1280-px window the page is no wider than the window and every display formula fits its
column; a progress bar shows as its last state, not as a line per refresh.

Without Chromium (or Playwright, or the docs tools) the module skips with one reason line;
under CI (``CI`` set to anything but empty, ``0``, ``false`` or ``no``, as ``.ci/run`` sets
it) that is a failure instead.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path
from urllib.parse import unquote, urldefrag, urlsplit

import pytest
from helpers_site import (
    CHROMIUM,
    expected_formulas,
    launch_args,
    load_module,
    page_source,
    serve,
    site_pages,
)

ROOT = Path(__file__).resolve().parents[1]
WINDOW = {"width": 1280, "height": 800}  # a laptop's browser window


def _unavailable():
    """Why the browser test cannot run here, or ''."""
    if not Path(CHROMIUM).exists():
        return f"{CHROMIUM} is missing (apt-get install chromium)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed (pip install -e '.[docs]')"
    try:
        import myst_nb  # noqa: F401
    except ImportError:
        return "the docs tools are not installed (pip install -e '.[docs]')"
    return ""


def _in_ci():
    """Whether ``CI`` says this is a CI run: set, and not empty, 0, false or no."""
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


# Outside CI a missing tool skips the module with one line. Under CI the module stays
# collected and the fixture fails each test instead: a collection error would stop the
# rest of the suite from running.
UNAVAILABLE = _unavailable()
if UNAVAILABLE and not _in_ci():
    pytest.skip(f"browser test skipped: {UNAVAILABLE}", allow_module_level=True)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    if UNAVAILABLE:
        pytest.fail(f"the browser test cannot run in CI: {UNAVAILABLE}", pytrace=False)
    prebuilt = os.environ.get("TEAC_NP_SITE_DIR")
    if prebuilt:
        out = Path(prebuilt).resolve()
        assert (out / "docs" / "index.html").is_file(), f"TEAC_NP_SITE_DIR={out} is no site"
    else:
        out = tmp_path_factory.mktemp("site") / "site"
        assert load_module(ROOT / "docs" / "build.py").build(out, small=True) == 0, "build failed"
    return out


@pytest.fixture(scope="module")
def visits(site, tmp_path_factory):
    """``{page: what the browser saw}`` for every HTML page, plus the off-site requests."""
    from playwright.sync_api import sync_playwright

    profile = tmp_path_factory.mktemp("chromium-profile")
    blocked, seen = [], {}
    with serve(site) as base, sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            str(profile), executable_path=CHROMIUM, headless=True, args=launch_args(),
            viewport=WINDOW)

        def route(r):
            if urlsplit(r.request.url).hostname == "127.0.0.1":
                r.continue_()
            else:
                blocked.append(r.request.url)
                r.abort()

        context.set_default_timeout(120_000)  # a loaded machine (CI's 2 cores) is slow, not broken
        context.route("**/*", route)
        for page_path in site_pages(site):
            seen[page_path] = visit(context, f"{base}/{page_path}")
        context.close()
    shutil.rmtree(profile, ignore_errors=True)
    print(f"\nchecked {len(seen)} pages: "
          f"{sum(v['formulas'] for v in seen.values())} formulas typeset, "
          f"{sum(len(v['images']) for v in seen.values())} images, "
          f"{sum(len(v['links']) for v in seen.values())} internal links, "
          f"{len(blocked)} off-site requests")
    return seen, blocked


READ_PAGE = """async () => {
  if (window.MathJax && MathJax.startup && MathJax.startup.promise) {
    await MathJax.startup.promise;
  }
  await Promise.all([...document.images].map(i => i.decode().catch(() => null)));
  await document.fonts.ready;
  const main = document.querySelector('article') || document.body;
  const items = (window.MathJax && MathJax.startup && MathJax.startup.document)
    ? MathJax.startup.document.math : [];
  return {
    width: document.documentElement.scrollWidth,
    window: window.innerWidth,
    wide: [...items].filter(m => m.display && m.typesetRoot
                                 && m.typesetRoot.scrollWidth > m.typesetRoot.clientWidth + 1)
      .map(m => `${m.typesetRoot.scrollWidth} px in ${m.typesetRoot.clientWidth}: `
                + m.math.trim().slice(0, 60)),
    formulas: main.querySelectorAll('mjx-container').length,
    errors: [...document.querySelectorAll('mjx-merror, [data-mjx-error]')]
      .map(e => e.getAttribute('data-mjx-error') || e.textContent).slice(0, 5),
    images: [...document.images].map(i => ({src: i.currentSrc || i.src,
                                          width: i.naturalWidth, ok: i.complete})),
    figures: main.querySelectorAll('.cell_output img').length,
    streams: [...main.querySelectorAll('.cell_output .output.stderr, .cell_output .output.stream')]
      .map(e => e.textContent),
    links: [...document.querySelectorAll('a[href]')].map(a => a.href),
    ids: [...document.querySelectorAll('[id], a[name]')].map(e => e.id || e.name),
  };
}"""


def visit(context, url):
    page = context.new_page()
    console = []
    page.on("console", lambda m: console.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: console.append(str(e)))
    response = page.goto(url, wait_until="load")
    seen = page.evaluate(READ_PAGE)
    page.close()
    origin = f"{urlsplit(url).scheme}://{urlsplit(url).netloc}"
    seen.update(status=response.status if response else None, console=console,
                links=[h for h in seen["links"] if h.startswith(origin + "/")], origin=origin)
    return seen


def test_site_has_every_notebook_and_derivation_page(site):
    pages = set(site_pages(site))
    for source in [*ROOT.glob("notebooks/[0-9][0-9]_*.py"), *ROOT.glob("derivations/*.md")]:
        page = source.relative_to(ROOT).with_suffix(".html").as_posix()
        assert page in pages, f"{source.relative_to(ROOT)} has no page {page} in the site"
    assert "docs/cli.html" in pages and "results/README.html" in pages
    redirect = (site / "index.html").read_text()
    assert 'url=docs/index.html' in redirect and "docs/index.html" in pages


def test_site_makes_no_request_off_this_machine(visits):
    _, blocked = visits
    assert blocked == [], f"requests to other hosts (blocked): {sorted(set(blocked))[:10]}"


def test_every_page_loads_without_a_console_error(visits):
    seen, _ = visits
    bad = {p: (v["status"], v["console"][:3]) for p, v in seen.items()
           if v["status"] != 200 or v["console"]}
    assert not bad, f"pages that failed to load or logged errors: {bad}"


def test_every_formula_of_a_source_is_typeset_without_error(site, visits):
    seen, _ = visits
    wrong = {}
    for page, v in seen.items():
        source = page_source(ROOT, page)
        expected = expected_formulas(source) if source else 0
        if v["errors"] or v["formulas"] != expected:
            wrong[page] = f"{v['formulas']} typeset, {expected} in the source, errors {v['errors']}"
    assert not wrong, f"maths not typeset as written: {wrong}"
    assert sum(v["formulas"] for v in seen.values()) > 500  # the derivations are mostly maths


def test_no_page_is_wider_than_the_window_and_every_display_fits(visits):
    """A formula wider than the column is cut off at its edge (a display scrolls sideways
    inside it) or, inline, widens the whole page past the window."""
    seen, _ = visits
    bad = {}
    for page, v in seen.items():
        if v["width"] > v["window"]:
            bad[page] = [f"the page is {v['width']} px wide in a {v['window']}-px window"]
        if v["wide"]:
            bad.setdefault(page, []).extend(v["wide"])
    assert not bad, "pages wider than the window, or display formulas cut off:\n" + "\n".join(
        f"{page}: {'; '.join(what)}" for page, what in sorted(bad.items()))


PROGRESS_BAR = re.compile(r"^\s*\d+%\|.*\|\s*\d+/\d+")  # tqdm: " 20%|██   | 500/2500 ..."


def test_a_progress_bar_shows_once_not_once_per_refresh(visits):
    """As in the committed .ipynb (scripts/sync_notebooks.py's ``tidy_streams``): of a bar
    that rewrote its line with carriage returns, only the last state is on the page."""
    seen, _ = visits
    repeated = {}
    for page, v in seen.items():
        for text in v["streams"]:
            bars = [PROGRESS_BAR.match(line) is not None for line in text.splitlines()]
            if any(a and b for a, b in zip(bars, bars[1:], strict=False)):
                repeated[page] = sum(bars)
    assert not repeated, f"pages with a progress bar line per refresh (lines): {repeated}"


def test_every_image_decodes(visits):
    seen, _ = visits
    broken = [(p, i["src"]) for p, v in seen.items() for i in v["images"]
              if not (i["ok"] and i["width"] > 0)]
    assert not broken, f"images that do not decode: {broken[:10]}"


def test_each_notebook_page_shows_every_figure_its_notebook_saves(site, visits):
    seen, _ = visits
    figures = load_module(ROOT / "docs" / "build.py").figure_dir(site)
    for source in sorted(ROOT.glob("notebooks/[0-9][0-9]_*.py")):
        saved = sorted(figures.glob(f"{source.stem[:2]}_*.png")) if figures.is_dir() else []
        page = f"notebooks/{source.stem}.html"
        if not figures.is_dir():  # a prebuilt site without its figure directory
            assert seen[page]["figures"] > 0, page
            continue
        assert saved, f"{source.name} saved no figure during the build"
        assert seen[page]["figures"] == len(saved), (
            f"{page} shows {seen[page]['figures']} figures; its notebook saved "
            f"{[p.name for p in saved]}")


def test_every_internal_link_and_anchor_resolves(site, visits):
    seen, _ = visits
    ids = {page: set(v["ids"]) for page, v in seen.items()}
    broken = []
    for page, v in seen.items():
        for href in v["links"]:
            url, fragment = urldefrag(href)
            target = unquote(urlsplit(url).path).lstrip("/") or "index.html"
            if target.endswith("/"):
                target += "index.html"
            if not (site / target).is_file():
                broken.append(f"{page} -> {target} (no such file)")
            elif fragment and target.endswith(".html"):
                known = ids.get(target) or set(re.findall(r'id="([^"]+)"',
                                                          (site / target).read_text()))
                if unquote(fragment) not in known:
                    broken.append(f"{page} -> {target}#{fragment} (no such anchor)")
    assert not broken, "broken links:\n" + "\n".join(sorted(set(broken))[:30])
