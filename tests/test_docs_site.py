"""The built documentation site: math typeset by a script the site serves itself, no raw Sphinx
roles on any page, every picture under docs/ shown on some page, every dotted name the README and
the docs mention documented on the API pages."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import zlib
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urljoin

import pytest
from cli_process import ROOT


class _Page(HTMLParser):
    """The ``src`` of every ``<img>`` and ``<script>``, the ``href`` of every stylesheet."""

    def __init__(self) -> None:
        super().__init__()
        self.images: list[str] = []
        self.scripts: list[str] = []
        self.styles: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img" and a.get("src"):
            self.images.append(a["src"])
        elif tag == "script" and a.get("src"):
            self.scripts.append(a["src"])
        elif tag == "link" and a.get("rel") == "stylesheet":
            self.styles.append(a["href"])


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings")
    out = tmp_path_factory.mktemp("site")
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env={**__import__("os").environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def _pages(site: Path) -> dict[str, tuple[str, _Page]]:
    """Every HTML page of the site by its path from the site root (``model/index.html``)."""
    found = {}
    for f in site.rglob("*.html"):
        text = f.read_text(encoding="utf-8")
        page = _Page()
        page.feed(text)
        found[f.relative_to(site).as_posix()] = (text, page)
    return found


def _target(page: str, ref: str) -> str | None:
    """A page's relative reference as a path from the site root; None for another site's."""
    if re.match(r"^[a-z]+:", ref) or ref.startswith("//"):
        return None
    return unquote(urljoin("http://site/" + page, ref.split("#")[0].split("?")[0]))[len("http://site/") :]


def test_the_model_page_has_math_typeset_by_a_script_the_site_serves(site):
    text, page = _pages(site)["model/index.html"]
    blocks = re.findall(r'<div class="arithmatex">(.*?)</div>', text, flags=re.S)
    assert len(blocks) >= 4 and any(r"\ddot\theta" in b for b in blocks)  # the equations of motion
    assert '<span class="arithmatex">' in text  # inline math too
    scripts = [_target("model/index.html", s) for s in page.scripts]
    assert "assets/katex/katex.min.js" in scripts and "assets/katex/contrib/auto-render.min.js" in scripts
    for s in scripts:
        assert s is not None and (site / s).is_file(), s  # served from the site: it renders offline
    styles = [_target("model/index.html", s) for s in page.styles]
    assert "assets/katex/katex.min.css" in styles
    css = (site / "assets/katex/katex.min.css").read_text()
    fonts = set(re.findall(r"url\((fonts/[^)]+\.woff2)\)", css))
    assert len(fonts) >= 10 and all((site / "assets/katex" / f).is_file() for f in fonts)
    assert "```" not in text and "beta J - m12^2" not in text  # no equation left as ASCII in a code block


def test_no_page_shows_a_raw_sphinx_role(site):
    raw = {
        name: sorted(set(re.findall(r":(?:func|class|data|meth|mod|attr|exc|obj):`?[\w.]*", text)))
        for name, (text, _) in _pages(site).items()
    }
    assert {k: v for k, v in raw.items() if v} == {}


def test_the_role_check_sees_one():
    assert re.findall(r":(?:func|class|data|meth|mod|attr|exc|obj):`?[\w.]*", "see :func:`twsbr_gym.x`") == [":func:`twsbr_gym.x"]


def test_every_png_and_gif_under_docs_is_shown_on_some_page_with_a_caption(site):
    shown: dict[str, tuple[str, str]] = {}
    for name, (_, page) in _pages(site).items():
        for src in page.images:
            target = _target(name, src)
            if target:
                shown[target] = (name, src)
    pictures = sorted(
        p.relative_to(ROOT / "docs").as_posix() for p in (ROOT / "docs").rglob("*") if p.suffix.lower() in (".png", ".gif")
    )
    assert "robot-push.gif" in pictures and len(pictures) >= 15
    assert [p for p in pictures if p not in shown] == []
    for picture, (name, src) in shown.items():  # each followed by its caption: an emphasised line after it
        text = _pages(site)[name][0]
        after = text[text.index(f'src="{src}"') :].split("</p>", 1)[1].lstrip()
        caption = re.match(r"<p><em>(.*?)</em></p>", after, flags=re.S)
        assert caption and len(re.sub(r"<[^>]+>", "", caption[1])) >= 40, (picture, name)


def test_the_robot_animation_is_on_the_environment_page(site):
    _, page = _pages(site)["env/index.html"]
    assert "robot-push.gif" in {Path(_target("env/index.html", s) or "").name for s in page.images}


def _inventory(site: Path) -> set[str]:
    """The names in the site's Sphinx inventory (``objects.inv``, written by mkdocstrings)."""
    data = (site / "objects.inv").read_bytes()
    body = zlib.decompress(data.split(b"\n", 4)[4]).decode()
    return {line.split(" ", 1)[0] for line in body.splitlines() if line.strip()}


def test_every_dotted_name_the_readme_and_the_docs_mention_is_on_the_api_pages(site):
    names = _inventory(site)
    assert "twsbr_gym.controllers.make_controller" in names and "twsbr_gym.controllers.sb3_adapter.SB3VecEnv" in names
    texts = [ROOT / "README.md", *(ROOT / "docs").rglob("*.md")]
    mentioned = {m for f in texts for m in re.findall(r"`(twsbr_gym(?:\.\w+)+)", f.read_text())}
    assert len(mentioned) >= 20
    assert sorted(m for m in mentioned if m not in names and not m.startswith("twsbr_gym.__")) == []


def test_no_page_links_an_invented_repository():
    yaml = pytest.importorskip("yaml")

    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text().split("\nplugins:")[0])
    assert "repo_url" not in config  # the project has no public repository yet: nothing may point at one


# -- the site as a person sees it: rendered, in a browser 1,280 px wide ---------------------------

RAW_REST = {
    "a reST table rule": r"={4,}(?: +={4,})+",
    "a reST literal-block marker": r"::\s*$|\s::\s",
    "an escaped pipe": r"\\\|",
    "a Sphinx role": r":(?:func|class|data|meth|mod|attr|exc|obj):`",
}
"""What must not be read on a page outside code: reST that mkdocs did not render."""

EMPTY_VALUE = re.compile(r"<code>[A-Za-z_][\w.]* = (?:\{\}|\[\])</code>")
"""An attribute shown with an empty container as its value: true only before its module fills it."""

MATH_IN_CODE = re.compile(r"\*\*\d|\^|\\[a-z]+|sqrt\(|\bexp\(| [<>]= ")
"""A code span that holds a formula (a power, a root, a TeX command, an inequality) rather than a
name, a value or a command: it belongs in KaTeX."""


def _prose(html: str) -> str:
    """A page's visible text outside code blocks, code spans, scripts and styles, one line per
    paragraph or table cell."""
    body = re.sub(r"<(pre|code|script|style|svg)\b.*?</\1>", " ", html, flags=re.S)
    body = re.sub(r"</(p|li|td|th|h\d|div|dt|dd)>", "\n", body)
    return re.sub(r"<[^>]+>", "", body)


def _raw_rest(html: str) -> dict[str, list[str]]:
    found: dict[str, list[str]] = {}
    for line in _prose(html).splitlines():
        for what, pattern in RAW_REST.items():
            if re.search(pattern, line):
                found.setdefault(what, []).append(line.strip()[:80])
    return found


def _math_in_code(html: str) -> list[str]:
    """Code spans in running text (not in code blocks or tables of commands) that hold a formula."""
    body = re.sub(r"<(pre|script|style)\b.*?</\1>", " ", html, flags=re.S)
    spans = re.findall(r"<code>([^<]*)</code>", body)
    return [s for s in spans if MATH_IN_CODE.search(s) and "twsbr" not in s and "--" not in s]


def test_no_page_shows_raw_rest_an_escaped_pipe_or_a_formula_in_code_font(site):
    raw = {name: r for name, (text, _) in _pages(site).items() if (r := _raw_rest(text))}
    assert raw == {}
    assert {name: EMPTY_VALUE.findall(text) for name, (text, _) in _pages(site).items() if EMPTY_VALUE.search(text)} == {}
    coded = {  # the API pages quote their docstrings' code expressions as code
        name: m for name, (text, _) in _pages(site).items() if not name.startswith("api/") and (m := _math_in_code(text))
    }
    assert coded == {}


def test_the_page_checks_see_what_they_refuse():
    page = (
        "<p>text</p><pre>==== ====</pre><p>===== =====</p><p>SuiteResult ::</p><td>lqr\\|sfsmc</td>"
        "<p>see :func:`f`</p><p>see <code>2**62 + k</code> and <code>sqrt(x)</code>, not <code>Q = diag(1, 2)</code></p>"
    )
    assert sorted(_raw_rest(page)) == sorted(RAW_REST)
    assert _math_in_code(page) == ["2**62 + k", "sqrt(x)"]
    assert _raw_rest("<p>a::b, x = {a}</p><pre>x = {}</pre><code>a \\| b</code>") == {}
    assert EMPTY_VALUE.findall("<h2><code>OPTIMIZERS = {}</code></h2><code>N = 3</code>") == ["<code>OPTIMIZERS = {}</code>"]


PROBE = """
window.addEventListener("load", () => setTimeout(() => {
  const column = document.querySelector(".md-content__inner");
  const width = column.getBoundingClientRect().width;
  const wide = (el) => el.scrollWidth > width + 1;
  const out = {
    column: width,
    tables: [...column.querySelectorAll("table")].filter(wide).map((t) => [t.scrollWidth, t.innerText.slice(0, 50)]),
    equations: [...column.querySelectorAll(".arithmatex")].filter(wide).map((k) => [k.scrollWidth, k.textContent.slice(0, 50)]),
    untypeset: [...column.querySelectorAll(".arithmatex")]
      .filter((a) => !a.querySelector(".katex") || a.querySelector(".katex-error")).map((a) => a.textContent.slice(0, 50)),
    math: column.querySelectorAll(".katex").length,
  };
  const pre = document.createElement("pre");
  pre.id = "probe-result";
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
}, 300));
"""
"""Measures a page once KaTeX has run: the text column's width, every table and formula wider than
it, every formula KaTeX did not typeset."""

BROWSER_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--allow-file-access-from-files",
    "--window-size=1280,900",
    "--virtual-time-budget=5000",
)


def _browser() -> str | None:
    import shutil

    found = next((shutil.which(b) for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)), None)
    if found is None and os.environ.get("TWSBR_REQUIRE_BROWSER") == "1":  # CI installs Chromium: never skipped there
        pytest.fail("no Chromium on this machine (CI installs Debian's chromium)")
    return found


def _render(browser: str, page: Path, profile: Path) -> dict:
    """``page`` as Chromium lays it out at 1,280 px, measured by `PROBE` (injected into a copy)."""
    import json

    html = page.read_text(encoding="utf-8").replace("</body>", f"<script>{PROBE}</script></body>")
    probed = page.with_name("probed-" + page.name)
    probed.write_text(html, encoding="utf-8")
    dom = subprocess.run(
        [browser, *BROWSER_FLAGS, f"--user-data-dir={profile}", "--dump-dom", probed.as_uri()],
        capture_output=True,
        text=True,
        timeout=120,
    ).stdout
    found = re.search(r'<pre id="probe-result">(.*?)</pre>', dom, flags=re.S)
    assert found, f"{page}: the page did not finish loading in Chromium"
    return json.loads(found[1].replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&"))


@pytest.fixture(scope="module")
def rendered(site, tmp_path_factory) -> dict[str, dict]:
    browser = _browser()
    if browser is None:
        pytest.skip("no Chromium on this machine")
    from concurrent.futures import ThreadPoolExecutor

    pages = sorted(p for p in site.rglob("index.html") if "probed-" not in p.name)
    profiles = tmp_path_factory.mktemp("chromium")
    with ThreadPoolExecutor(2) as pool:
        results = pool.map(lambda kp: _render(browser, kp[1], profiles / str(kp[0])), enumerate(pages))
        return {p.relative_to(site).as_posix(): r for p, r in zip(pages, results, strict=True)}


def test_every_table_and_formula_fits_the_text_column_at_1280_px(rendered):
    assert len(rendered) >= 18 and all(r["column"] >= 600 for r in rendered.values())
    assert {name: r["tables"] for name, r in rendered.items() if r["tables"]} == {}
    assert {name: r["equations"] for name, r in rendered.items() if r["equations"]} == {}


def test_every_formula_is_typeset_by_katex(rendered):
    assert {name: r["untypeset"] for name, r in rendered.items() if r["untypeset"]} == {}
    assert rendered["model/index.html"]["math"] >= 12 and rendered["robustness/index.html"]["math"] >= 10


def test_the_browser_check_sees_an_overwide_table_and_an_untypeset_formula(tmp_path):
    browser = _browser()
    if browser is None:
        pytest.skip("no Chromium on this machine")
    cells = "".join(f"<td>column-number-{k}-with-a-long-name</td>" for k in range(30))
    page = tmp_path / "index.html"
    page.write_text(
        '<html><body><div class="md-content__inner" style="width:700px"><table><tr>' + cells + "</tr></table>"
        '<span class="arithmatex">\\(x^2\\)</span></div></body></html>'
    )
    r = _render(browser, page, tmp_path / "profile")
    assert r["column"] == 700 and len(r["tables"]) == 1 and r["tables"][0][0] > 700
    assert r["untypeset"] == ["\\(x^2\\)"]
