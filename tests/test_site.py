"""The static site (pitrepro.build.site) in a real headless Chromium with the network off.

Notebook 03 is executed once per session in FAST mode (figures into a temporary folder) and a tiny notebook is
added as a second chapter; the site is built from them with a small README (reference, set-up lines, a claims
table) and loaded from ``file://``.  On every page: no request may leave ``file://`` (or the in-page
``data:``/``about:``/``blob:`` schemes), nothing is logged as a console error, every image loads, no raw ``$``
math is left in the visible prose (code cells and printed output, where a ``$`` is not math, are left out), the
sidebar lists the chapters and the previous / next links follow the reading order.  The gallery's captions are
all different, the search finds a heading and goes there, the claims page gives every row a status and a link
to a section that exists, and the Meshcat scene is drawn and plays its animation in a loop while in view.
Screenshots go to ``build/test_site/``.

Needs Debian's ``chromium`` (``apt-get install -y chromium``) and the ``playwright`` Python package (which
drives that browser; its own browser download is not used).
"""

import html
import io
import json
import os
import re
import time
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pytest

from pitrepro.config import REPO_ROOT

# not in the quick tier; under pytest-xdist (--dist loadgroup) one worker holds the session's Chromium and site
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("browser")]

LOCAL_SCHEMES = ("file:", "data:", "about:", "blob:")
SHOTS = REPO_ROOT / "build" / "test_site"
#: Part of the Meshcat view that must differ from an empty scene: with the default framing on the rod and the ring
#: (pitrepro.viz.Scene.set_camera) the task and the arm cover about 30 % of it, a camera placed far from the task
#: about 5 %, an empty or failed canvas 0 %.  The lower bound applies while the notebook places the camera itself.
MIN_DRAWN_FRAMED, MIN_DRAWN = 0.15, 0.02
#: A README in the shape of the project's: the paper in the first paragraph, a Quick start, a figure table and
#: the claims table (one row per status; the notebook names of the "where" column are linked to their pages).
README = """# pitrepro

A package that reproduces A. Author, B. Second and C. Third, *A Title of the Paper* (2023; find it on
[arXiv](https://arxiv.org/search/?query=A+Title)). A small library does it.

## Quick start

```bash
pip install -r environment.txt
python -m pitrepro figures
```

## Figures, notebooks and modules

| Figure (file in `figures/`) | notebook |
|---|---|
| Fig. 3: block scheme of the incremental controller (`fig3_block_scheme`) | `03_adaptive_impedance_control` |

## Claims: what the paper says, what we measure

Every number below is printed by the notebook named.

| claim (paper) | what we measure | where |
|---|---|---|
| Dithering overcomes friction | Tracks the dithered reference. The goal holds | `03_adaptive_impedance_control` |
| Force feedback keeps the lateral force small | Larger. **Differs from the paper.** | `03_adaptive_impedance_control` |
| The spiral is slower | **the ergodic search is not the fastest** | `07_tiny`, bench |
| A second section, with $\\\\omega$ | seen in the tiny notebook | `07_tiny` |
"""


@pytest.fixture(scope="session")
def site(tmp_path_factory):
    from pitrepro.build.notebooks import run_notebook
    from pitrepro.build.site import build_site

    root = tmp_path_factory.mktemp("site")
    old = os.environ.get("PITREPRO_FIGURES")
    os.environ["PITREPRO_FIGURES"] = str(root / "figures")
    try:
        run_notebook("03", fast=True, output_dir=root / "notebooks")
    finally:
        if old is None:
            os.environ.pop("PITREPRO_FIGURES")
        else:
            os.environ["PITREPRO_FIGURES"] = old
    _tiny_notebook(root / "notebooks" / "07_tiny.ipynb")  # a second chapter
    claims = root / "claims.json"
    claims.write_text(json.dumps([{"claim": "the rod steers the ring: lateral force with $d_{o,\\min} = 0.5$",
                                   "value": 1.27, "unit": "N", "notebook": "03"}]))
    readme = root / "README.md"
    readme.write_text(README, encoding="utf-8")
    index = build_site(notebooks_dir=root / "notebooks", figures_dir=root / "figures", out=root / "out",
                       claims=claims, readme=readme)
    import nbformat

    executed = nbformat.read(root / "notebooks" / "03_adaptive_impedance_control.ipynb", as_version=4)
    own_camera = any(re.search(r"set_camera\(\s*(\(|\[|position=)", cell.source) for cell in executed.cells
                     if cell.cell_type == "code")
    return index, sorted(p.stem for p in (root / "figures").glob("*.png")), own_camera


# the visible text without code (cell inputs, printed output, inline code), where a "$" is not math
_PROSE_TEXT = """() => {
  const code = Array.from(document.querySelectorAll('.jp-InputArea, pre, code'));
  const shown = code.map(e => e.style.display);
  code.forEach(e => { e.style.display = 'none'; });
  const text = document.body.innerText;
  code.forEach((e, i) => { e.style.display = shown[i]; });
  return text;
}"""


def _open(browser, path: Path):
    """A page of a fresh offline context, loaded from ``path`` and typeset; returns ``(page, requests, errors)``
    (``errors``: what the page and its frames log as console errors, and uncaught exceptions, as they come)."""
    context = browser.new_context(offline=True, viewport={"width": 1200, "height": 900})
    requests, errors = [], []
    context.on("request", lambda request: requests.append(request.url))
    context.set_default_timeout(120_000)  # generous: the machines running the tests may be loaded
    page = context.new_page()
    page.on("console", lambda message: errors.append(message.text) if message.type == "error" else None)
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.goto(path.as_uri(), wait_until="load")
    page.wait_for_function("() => window.MathJax && MathJax.Hub && MathJax.Hub.queue.pending === 0"
                           " && MathJax.Hub.queue.running === 0 && document.querySelector('.MathJax') !== null",
                           timeout=60_000)
    return page, requests, errors


def _check_page(page, requests, errors) -> list:
    """The checks shared by every page; returns the images (src, naturalWidth)."""
    outside = [url for url in requests if not url.startswith(LOCAL_SCHEMES)]
    assert not outside, f"requests outside file://: {outside[:5]}"
    assert any(url.startswith("file:") and "MathJax" in url for url in requests)  # the bundled copy was used
    images = page.evaluate("() => Array.from(document.images).map(i => [i.currentSrc, i.complete, i.naturalWidth])")
    broken = [src[:80] for src, complete, width in images if not (complete and width > 0)]
    assert not broken, f"images that did not load: {broken}"
    text = page.evaluate(_PROSE_TEXT)
    raw = re.findall(r".{0,40}\$.{0,40}", text)
    assert not raw, f"raw $ math left in the text: {raw[:5]}"
    assert page.evaluate("() => document.querySelectorAll('.MathJax, .MathJax_Display').length") > 0
    page.wait_for_timeout(300)  # what the fonts and late scripts log
    assert not errors, f"console errors: {errors[:5]}"
    return images


def _sidebar(page) -> dict:
    """The sidebar as the reader sees it: chapter titles and addresses, the current entry, the sections shown."""
    return page.evaluate("""() => {
      const bar = document.querySelector('nav.pitrepro-sidebar');
      if (!bar) return null;
      const chapters = Array.from(bar.querySelectorAll('.chapters > li > details > summary > a'))
        .map(a => [a.textContent, a.href]);
      const current = bar.querySelector('.current a');
      const shown = Array.from(bar.querySelectorAll('.chapters .sections a')).filter(a => a.checkVisibility())
        .map(a => a.href);
      return {chapters, current: current ? current.href : null, shown,
              search: bar.querySelector('input[type=search]') !== null,
              visible: bar.getBoundingClientRect().width > 100};
    }""")


def _prev_next(page) -> tuple:
    """The addresses of the previous and next links (None where there is none)."""
    return tuple(page.evaluate("rel => { const a = document.querySelector(`nav.pitrepro-prevnext a[rel=${rel}]`);"
                               " return a ? a.href : null; }", rel) for rel in ("prev", "next"))


def _missing_anchors(urls) -> list:
    """The ``file://`` addresses among ``urls`` whose page holds no element with their fragment as its id (read
    from the page's file: loading a notebook page again in the browser would only repeat the parse)."""
    ids = {}
    missing = []
    for url in urls:
        page_url, _, anchor = url.partition("#")
        if page_url not in ids:
            text = Path(unquote(page_url.removeprefix("file://"))).read_text(encoding="utf-8")
            ids[page_url] = {html.unescape(found) for found in re.findall(r"""\bid=["']([^"']*)["']""", text)}
        if anchor and not {anchor, unquote(anchor)} & ids[page_url]:
            missing.append(url)
    return missing


def _search(page, query: str) -> list:
    """Type ``query`` in the sidebar's search box; the results' addresses, best first."""
    box = page.locator("#pitrepro-search")
    box.fill("")
    box.type(query, delay=5)
    page.wait_for_function("() => !document.getElementById('pitrepro-results').hidden")
    return page.evaluate("() => Array.from(document.querySelectorAll('#pitrepro-results a')).map(a => a.href)")


def test_the_request_log_sees_what_a_page_and_its_srcdoc_frames_fetch(browser, tmp_path):
    """The check of the pages could fail: a CDN script and an image inside an ``<iframe srcdoc>`` are seen."""
    page_file = tmp_path / "cdn.html"
    page_file.write_text('<html><head><script src="https://cdn.example.org/lib.js"></script></head><body>'
                         '<iframe srcdoc="&lt;img src=&quot;http://images.example.org/x.png&quot;&gt;"></iframe>'
                         '</body></html>')
    context = browser.new_context(offline=True)
    requests = []
    context.on("request", lambda request: requests.append(request.url))
    page = context.new_page()
    page.goto(page_file.as_uri(), wait_until="load")
    page.wait_for_timeout(500)
    context.close()
    outside = {url for url in requests if not url.startswith(LOCAL_SCHEMES)}
    assert outside == {"https://cdn.example.org/lib.js", "http://images.example.org/x.png"}


def test_the_console_log_sees_an_error(browser, tmp_path):
    """The console check could fail: a script's error and a font refused from ``file://`` are seen."""
    page_file = tmp_path / "errors.html"
    page_file.write_text("<html><head><style>@font-face {font-family: X; src: url('about:blank')}</style></head>"
                         "<body><p style='font-family: X'>text</p><script>console.error('broken')</script>"
                         "</body></html>")
    context = browser.new_context(offline=True)
    page = context.new_page()
    errors = []
    page.on("console", lambda message: errors.append(message.text) if message.type == "error" else None)
    page.goto(page_file.as_uri(), wait_until="load")
    page.wait_for_timeout(500)
    context.close()
    assert "broken" in errors and any("font" in error for error in errors), errors


def test_index_offline(browser, site):
    index, figures, _ = site
    page, requests, errors = _open(browser, index)
    page.evaluate("() => Array.from(document.images).forEach(i => { i.loading = 'eager'; })")
    page.wait_for_function("() => Array.from(document.images).every(i => i.complete)", timeout=30_000)
    images = _check_page(page, requests, errors)
    assert len(images) == len(figures) > 0
    # the landing page: the paper, a line per chapter, the set-up lines
    assert "A. Author, B. Second and C. Third, A Title of the Paper (2023)" in page.locator(".reference").inner_text()
    chapters = page.evaluate("() => Array.from(document.querySelectorAll('ol.chapter-list > li'))"
                             ".map(li => [li.querySelector('a').innerText, li.innerText])")
    assert len(chapters) == 2
    assert all(len(text) > len(title) + 10 for title, text in chapters), chapters  # a title, then what it teaches
    assert "Some math" in chapters[1][1]  # a notebook without a line of its own: its first sentence
    assert "python -m pitrepro figures" in page.locator("pre.setup").inner_text()
    sidebar = _sidebar(page)
    assert sidebar and sidebar["search"] and sidebar["visible"]
    assert [href.rsplit("/", 1)[1] for _, href in sidebar["chapters"]] == [
        "03_adaptive_impedance_control.html", "07_tiny.html"]
    prev, next_ = _prev_next(page)
    assert prev is None and next_.endswith("notebooks/03_adaptive_impedance_control.html")
    # the captions: one per figure, all different, from the README where it has one
    captions = page.evaluate("() => Array.from(document.querySelectorAll('.gallery figcaption'))"
                             ".map(c => c.firstChild.textContent.trim())")
    assert len(captions) == len(figures) and len(set(captions)) == len(captions), captions
    by_figure = dict(zip(page.evaluate("() => Array.from(document.querySelectorAll('.gallery figure')).map(f => f.id)"),
                         captions))
    assert by_figure["fig3_block_scheme"] == "Fig. 3: block scheme of the incremental controller"
    # every gallery card links to an existing heading of the notebook page that saved the figure
    links = page.evaluate("() => Array.from(document.querySelectorAll('figure > a')).map(a => a.href)")
    assert len(links) == len(figures)
    assert all(link.partition("#")[2] for link in links), links
    assert not _missing_anchors(links)
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SHOTS / "index.png"), full_page=True)
    # the search: a heading of the tiny chapter, found from here, and Enter goes there
    results = _search(page, "second section")
    assert results and results[0].endswith("07_tiny.html#2.-Second-section,-with-$%5Comega$"), results[:3]
    with page.expect_navigation():
        page.locator("#pitrepro-search").press("Enter")
    assert page.url == results[0]
    assert page.evaluate("() => { const id = location.hash.slice(1); return (document.getElementById("
                         "decodeURIComponent(id)) || document.getElementById(id)) !== null; }")
    page.wait_for_function("() => window.MathJax && MathJax.Hub && MathJax.Hub.queue.pending === 0"
                           " && MathJax.Hub.queue.running === 0")
    prev, next_ = _prev_next(page)  # the last chapter: back to 03, on to the claims
    assert prev.endswith("notebooks/03_adaptive_impedance_control.html") and next_.endswith("/claims.html")
    assert _sidebar(page)["current"].endswith("07_tiny.html")
    page.wait_for_timeout(300)
    assert not errors, f"console errors: {errors[:5]}"
    page.context.close()


def test_claims_page(browser, site):
    index, _, _ = site
    page, requests, errors = _open(browser, index.parent / "claims.html")
    _check_page(page, requests, errors)
    assert _sidebar(page)["current"].endswith("/claims.html")
    rows = page.evaluate("""() => Array.from(document.querySelectorAll('table.paper-claims tbody tr')).map(r =>
      [r.cells[0].innerText, r.cells[2].innerText, Array.from(r.cells[3].querySelectorAll('a')).map(a => a.href)])""")
    assert [status for _, status, _ in rows] == ["agrees", "differs", "agrees in part", "agrees"], rows
    assert all(links for _, _, links in rows), rows  # every row links to the notebook that measures it
    assert not _missing_anchors([link for _, _, links in rows for link in links])
    # the rows link to the sections that measure them, where a heading says so
    assert rows[0][2][0].endswith("03_adaptive_impedance_control.html#5.-Dithering-against-friction-(Eq.-36)")
    assert rows[1][2][0].endswith("03_adaptive_impedance_control.html#4.-Force-feedback-(Eqs.-34%E2%80%9335)")
    assert rows[3][2][0].endswith("07_tiny.html#2.-Second-section,-with-$%5Comega$")
    assert "bench" in page.locator("table.paper-claims tbody tr").nth(2).locator("td").nth(3).inner_text()
    # the further claims file, then the notebooks' own checked statements, under labelled columns
    assert page.locator("#more + table td").first.inner_text().startswith("the rod steers")
    heads = page.evaluate("() => Array.from(document.querySelectorAll('table.claims th')).map(th => th.innerText)")
    assert heads == ["notebook", "statement", "holds"]
    holds = page.evaluate("() => Array.from(document.querySelectorAll('table.claims tbody tr'))"
                          ".map(r => r.cells[2].innerText)")
    assert holds and set(holds) <= {"yes", "NO"}
    prev, next_ = _prev_next(page)
    assert prev.endswith("notebooks/07_tiny.html") and next_.endswith("/departures.html")
    page.screenshot(path=str(SHOTS / "claims.png"), full_page=True)
    # the departures page, the last one: its sidebar, no next page, no console error
    departures = page.context.new_page()
    departures.on("console", lambda message: errors.append(message.text) if message.type == "error" else None)
    departures.goto(next_, wait_until="load")
    assert _sidebar(departures)["current"].endswith("/departures.html")
    sections = departures.evaluate("() => Array.from(document.querySelectorAll('.pitrepro-sidebar .current a'))"
                                   ".map(a => a.href).filter(h => h.includes('#'))")
    assert len(sections) >= 3 and not _missing_anchors(sections)  # the page's own sections, each an anchor
    assert _prev_next(departures) == (index.parent.joinpath("claims.html").as_uri(), None)
    departures.wait_for_timeout(500)
    assert not errors, f"console errors: {errors[:5]}"
    page.context.close()


def _drawn_fraction(shot: bytes, reference: bytes, threshold: int = 40) -> float:
    from PIL import Image

    a = np.asarray(Image.open(io.BytesIO(shot)).convert("RGB"), dtype=int)
    b = np.asarray(Image.open(io.BytesIO(reference)).convert("RGB"), dtype=int)
    h, w = min(a.shape[0], b.shape[0]), min(a.shape[1], b.shape[1])  # the iframe may sit on a half pixel
    a, b = a[:h, :w], b[:h, :w]
    return float(np.mean(np.abs(a - b).max(axis=2) > threshold))


def test_notebook_03_offline_with_the_meshcat_scene(browser, site, tmp_path):
    import nbformat

    from pitrepro.build.site import headings
    from pitrepro.viz import Scene

    index, _, own_camera = site
    minimum = MIN_DRAWN if own_camera else MIN_DRAWN_FRAMED
    page, requests, errors = _open(browser, index.parent / "notebooks" / "03_adaptive_impedance_control.html")
    _check_page(page, requests, errors)
    # the sidebar: both chapters, this one's h2 / h3 sections shown, the other's folded
    executed = nbformat.read(index.parent.parent / "notebooks" / "03_adaptive_impedance_control.ipynb", as_version=4)
    sections = [anchor for cell in executed.cells if cell.cell_type == "markdown"
                for level, anchor, _ in headings(cell.source) if level in (2, 3)]
    sidebar = _sidebar(page)
    assert sidebar["visible"] and len(sidebar["chapters"]) == 2
    assert sidebar["current"] == page.url
    assert [unquote(href.partition("#")[2]) for href in sidebar["shown"]] == [unquote(a) for a in sections]
    assert _prev_next(page) == (index.as_uri(), index.parent.joinpath("notebooks", "07_tiny.html").as_uri())
    frames = page.locator("iframe")
    assert frames.count() == 1
    scene = frames.first
    player = scene.element_handle().content_frame()
    # the animation waits below the fold, plays once scrolled into view, and loops past its end
    player.wait_for_function("() => document.documentElement.dataset.playing !== undefined")
    assert player.evaluate("() => document.documentElement.dataset.playing") == "no"
    scene.scroll_into_view_if_needed()
    player.wait_for_function("() => document.documentElement.dataset.playing === 'yes'", timeout=10_000)
    duration = player.evaluate("() => pitreproPlayer.duration")
    assert duration > 0
    player.evaluate("t => pitreproPlayer.seek(t)", duration - 0.02)
    player.wait_for_function("t => pitreproPlayer.time < t", arg=duration / 2, timeout=10_000)  # wrapped round
    assert player.evaluate("() => document.documentElement.dataset.playing") == "yes"
    assert player.locator("#pitrepro-play").is_visible()
    player.locator("#pitrepro-play").click()  # the button pauses it
    assert player.evaluate("() => [document.documentElement.dataset.playing, pitreproPlayer.playing]") == ["no", False]
    box = scene.bounding_box()
    # the same viewer with an empty scene, at the same size: what the canvas shows when nothing is drawn
    empty = tmp_path / "empty.html"
    Scene(start_server=False).save_html(empty)
    reference_page = page.context.new_page()
    reference_page.set_viewport_size({"width": int(box["width"]), "height": int(box["height"])})
    reference_page.goto(empty.as_uri(), wait_until="load")
    time.sleep(1.0)
    reference = reference_page.screenshot()
    reference_page.close()
    drawn = 0.0
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:  # the viewer draws on animation frames after its script ran
        shot = scene.screenshot()
        drawn = _drawn_fraction(shot, reference)
        if drawn > minimum:
            break
        time.sleep(0.5)
    SHOTS.mkdir(parents=True, exist_ok=True)
    (SHOTS / "03_meshcat.png").write_bytes(shot)
    outside = [url for url in requests if not url.startswith(LOCAL_SCHEMES)]
    assert not outside, f"the scene made requests outside file://: {outside[:5]}"
    # the framed task (rod, ring, the arm behind them) covers a good part of the view, not a few pixels
    assert drawn > minimum, f"only {drawn:.1%} of the Meshcat view differs from an empty scene"
    # the search: a heading of this chapter, and Enter goes there
    results = _search(page, "dithering friction")
    assert results and results[0].endswith("03_adaptive_impedance_control.html#5.-Dithering-against-friction-(Eq.-36)")
    with page.expect_navigation():
        page.locator("#pitrepro-search").press("Enter")
    assert page.url == results[0]
    assert not errors, f"console errors: {errors[:5]}"
    page.context.close()


def _tiny_notebook(path: Path) -> None:
    """An executed-looking notebook: math, a heading per section, a cell saving a figure, a widget output."""
    import nbformat
    from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook, new_output

    widget = new_output("display_data", data={"application/vnd.jupyter.widget-view+json": {
        "model_id": "abc", "version_major": 2, "version_minor": 0}, "text/plain": "interactive(children=(...))"})
    notebook = new_notebook(cells=[
        new_markdown_cell("# 07 — A tiny notebook\n\nSome math: $\\nu = 2$ cm/s."),
        new_markdown_cell("## 1. First section"),
        new_code_cell('plots.plot_a(save="fig_a")'),
        new_code_cell("interact(f)", outputs=[widget]),
        new_markdown_cell("## 2. Second section, with $\\omega$"),
        new_code_cell('save_figure(fig, "fig_b")  # and "not_a_figure"'),
    ])
    notebook.metadata["widgets"] = {"application/vnd.jupyter.widget-state+json": {"state": {}}}
    nbformat.write(notebook, path)


def test_site_pages_hold_no_cdn_script_and_no_widget_state(tmp_path, monkeypatch):
    from PIL import Image

    from pitrepro.build import site as site_module
    from pitrepro.build.site import build_site

    monkeypatch.setattr(site_module, "find_claims", lambda root=None: None)  # whatever lies beside the README

    (tmp_path / "nb").mkdir()
    (tmp_path / "fig").mkdir()
    _tiny_notebook(tmp_path / "nb" / "07_tiny.ipynb")
    for name in ("fig_a", "fig_b", "orphan"):
        Image.new("RGB", (800, 400), "white").save(tmp_path / "fig" / f"{name}.png")
    index = build_site(tmp_path / "nb", tmp_path / "fig", tmp_path / "out", readme=tmp_path / "none.md")
    page = (tmp_path / "out" / "notebooks" / "07_tiny.html").read_text(encoding="utf-8")
    scripts = re.findall(r"<script[^>]*\bsrc=\"([^\"]*)\"", page)
    assert scripts and all(not re.match(r"[a-z]+://", s) for s in scripts), scripts
    assert (tmp_path / "out" / scripts[0].split("?")[0].replace("../", "")).exists()  # the bundled MathJax
    assert "widget-view+json" not in page and "widget-state" not in page and "interactive(children" not in page
    gallery = index.read_text(encoding="utf-8")
    assert re.search(r'href="notebooks/07_tiny.html#1.-First-section"><img src="thumbs/fig_a.png"', gallery)
    assert 'href="notebooks/07_tiny.html#2.-Second-section,-with-$%5Comega$"' in gallery
    assert 'id="2.-Second-section,-with-$%5Comega$"' in page  # the anchor the gallery links to exists
    assert "saved by no executed notebook" in gallery  # orphan.png
    # no README: the captions are the section headings (without their numbers) and the names in words
    captions = re.findall(r"<figcaption>(.*?)<span", gallery)
    assert captions == ["First section — Fig a", "Second section, with $\\omega$ — Fig b", "Orphan"], captions
    with Image.open(tmp_path / "out" / "thumbs" / "fig_a.png") as thumb:
        assert thumb.size == (480, 240)
    assert not (tmp_path / "out" / "claims.html").exists()  # no claims file, no README, no numbers files
    assert "claims.html" not in gallery
    # the numbers files of the run (pitrepro.build.numbers) make the claims page
    (tmp_path / "fig" / "numbers").mkdir()
    (tmp_path / "fig" / "numbers" / "07_tiny.json").write_text(json.dumps({
        "notebook": "07_tiny", "mode": "fast", "claims": [{"text": "the peak stays below 2 N", "holds": True},
                                                          {"text": "the rms stays below 1 N", "holds": False}],
        "numbers": {"peak_force_N": {"value": 1.2345678, "tol": 0.5, "rel": None, "unit": "N"}}}))
    gallery = build_site(tmp_path / "nb", tmp_path / "fig", tmp_path / "out", readme=tmp_path / "none.md")
    assert "href='claims.html'" in gallery.read_text(encoding="utf-8")
    claims = (tmp_path / "out" / "claims.html").read_text(encoding="utf-8")
    assert "mode: fast" in claims and "<th>statement</th><th>holds</th>" in claims
    assert ("<td><a href=\"notebooks/07_tiny.html\">07</a></td><td>the peak stays below 2 N</td>"
            "<td class='holds-yes'>yes</td>") in claims
    assert "<td>the rms stays below 1 N</td><td class='holds-no'>NO</td>" in claims
    assert "<td><code>peak_force_N</code></td><td>1.235</td><td>N</td><td>± 0.5</td>" in claims
    search = (tmp_path / "out" / "_static" / "pitrepro" / "search_index.js").read_text(encoding="utf-8")
    entries = json.loads(search[search.index("=") + 1:].strip().rstrip(";"))
    assert {"t": "07 — A tiny notebook", "h": "1. First section", "u": "notebooks/07_tiny.html#1.-First-section",
            "x": ""} in entries


def test_the_readme_gives_the_reference_the_captions_and_the_claims():
    """The project's own README: the paper's reference, a caption for most figures, every claim with a status."""
    from pitrepro.build.site import CLAIM_STATUS_PHRASES, readme_captions, readme_claims, readme_reference

    readme = REPO_ROOT / "README.md"
    reference = readme_reference(readme)
    assert "Nemec" in reference["authors"] and "Pose Invariant Task Representation" in reference["title"]
    names = [p.stem for p in (REPO_ROOT / "figures").glob("*.png")]
    captions = readme_captions(readme, names)
    assert len(captions) >= len(names) // 2 and len(set(captions.values())) == len(captions)
    rows = readme_claims(readme)
    assert rows
    sources = {p.stem for p in (REPO_ROOT / "notebooks").glob("*.py")}
    for row in rows:
        assert row["status"] in {"agrees", "agrees in part", "differs"}
        assert row["notebooks"] and set(row["notebooks"]) <= sources, row["where"]
        phrase = next((s for p, s in CLAIM_STATUS_PHRASES if p in row["measured"].replace("*", "").lower()), None)
        assert row["status"] == (phrase or "agrees")


def test_captions_are_unique_whatever_their_sources():
    from pitrepro.build.site import figure_words, gallery_captions

    names = ["aic_dither_force", "aic_dither_tracking", "fig3_block_scheme", "search_coverage_2d", "a_b", "a__b"]
    captions = gallery_captions(names, own={"fig3_block_scheme": "The block scheme"},
                                readme={"search_coverage_2d": "Coverage", "a_b": "Same", "a__b": "Same"},
                                sections={n: "5. Dithering against friction (Eq. 36)" for n in names})
    assert len(set(captions.values())) == len(names), captions
    assert captions["aic_dither_force"] == "Dithering against friction (Eq. 36) — AIC dither force"
    assert captions["fig3_block_scheme"] == "The block scheme"
    assert captions["search_coverage_2d"] == "Coverage (search coverage 2-D)"
    assert figure_words("fig5_right_invariances") == "Fig. 5 right invariances"


def test_build_site_refuses_bad_input(tmp_path):
    from pitrepro.build.site import build_site, render_claims

    with pytest.raises(ValueError, match="no executed notebooks"):
        build_site(tmp_path, tmp_path, tmp_path / "out")
    (tmp_path / "nb").mkdir()
    _tiny_notebook(tmp_path / "nb" / "07_tiny.ipynb")
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "keep.txt").write_text("not a site")
    with pytest.raises(ValueError, match="not a pitrepro site"):
        build_site(tmp_path / "nb", tmp_path, foreign)
    assert (foreign / "keep.txt").exists()
    bad = tmp_path / "claims.json"
    bad.write_text("[1, 2]")
    with pytest.raises(ValueError, match="list of objects"):
        render_claims(bad)
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        render_claims(bad)
    with pytest.raises(ValueError, match="not found"):
        build_site(tmp_path / "nb", tmp_path, tmp_path / "out", notebooks=[tmp_path / "nb" / "08_missing.ipynb"])
    from pitrepro.build.site import render_numbers

    (tmp_path / "numbers").mkdir()
    (tmp_path / "numbers" / "x.json").write_text(json.dumps({"numbers": {"a": 1.0}}))
    with pytest.raises(ValueError, match="number 'a'"):
        render_numbers(tmp_path / "numbers")
    assert render_numbers(tmp_path / "nothing here") is None
    with pytest.raises(ValueError, match="thumbnail_width"):
        build_site(tmp_path / "nb", tmp_path, tmp_path / "out", thumbnail_width=0)


def test_a_claim_goes_to_the_section_that_measures_it():
    from pitrepro.build.site import Page, best_section

    page = Page(href="notebooks/05.html", title="05", chapter=True,
                sections=[(2, "s1", "1. The mockup"), (2, "s2", "2. The demonstration and its invariances"),
                          (2, "s3", "3. The conditions"), (2, "s5", "5. Monte Carlo: success rate")],
                texts={"s5": "fifty seeds per operator amplitude, the protective stop counted as a failure"})
    assert best_section(page, "Replay succeeds", "42 % of 50 seeds; the protective stop")[0] == "s5"
    assert best_section(page, "The invariant policy holds", "single runs", where="`05`, § 3")[0] == "s3"
    assert best_section(page, "Nothing in common", "at all") is None
