"""The built documentation site: math typeset by a script the site serves itself, no raw Sphinx
roles on any page, every picture under docs/ shown on some page, every dotted name the README and
the docs mention documented on the API pages."""

from __future__ import annotations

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
