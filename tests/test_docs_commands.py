"""Every command the README and the docs show runs: each fenced ``bash``/``sh`` and ``python``
block of ``README.md`` and ``docs/**/*.md``, in order, page by page, in a scratch copy of the
checkout's ``docs/`` (so nothing is written into the checkout).

A block runs as written, or as its declared cheap variant: an HTML comment on the line before it,

    <!-- cheap: OLD => NEW; OLD2 => NEW2 -->

replaces each ``OLD`` (which must occur in the block) by ``NEW`` for the run; the documented
``twsbr`` command must still parse as written (every option and value Typer checks). The comment
is in the page's source, so the cheap run is as public as the command. ``<!-- run-by: .ci/run -->``
marks a block that CI's own script runs as written (the README's test command), checked to be
there; ``<!-- file: NAME -->`` a Python block the page asks the reader to save as ``NAME`` (it is
saved so, and run). Nothing else is skipped: a block without a marker runs whole."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from cli_process import ROOT

SHELL = ("bash", "sh")
PYTHON = ("python",)
MARKER = re.compile(r"<!--\s*(cheap|run-by|file):\s*(.*?)\s*-->\s*$", flags=re.S)


@dataclass(frozen=True)
class Block:
    """One fenced block of a page: its language, its text, where it is and its declared variant."""

    page: str
    line: int
    language: str
    text: str
    cheap: tuple[tuple[str, str], ...] = ()
    run_by: str | None = None
    file: str | None = None

    @property
    def run_text(self) -> str:
        """The text that runs: the block with its cheap substitutions."""
        text = self.text
        for old, new in self.cheap:
            text = text.replace(old, new)
        return text

    def __str__(self) -> str:
        return f"{self.page}:{self.line}"


def blocks(text: str, page: str) -> list[Block]:
    """The runnable fenced blocks of a Markdown text (shell and Python), each with the marker on
    the line before it, if any."""
    found = []
    for m in re.finditer(r"^```(\w*)[^\n]*\n(.*?)^```", text, flags=re.S | re.M):
        language = m[1]
        if language not in SHELL + PYTHON:
            continue
        before = text[: m.start()].rstrip("\n").rsplit("\n", 1)[-1]
        marker = MARKER.search(before)
        cheap: tuple[tuple[str, str], ...] = ()
        kind, value = (marker[1], marker[2]) if marker else (None, None)
        if kind == "cheap":
            parts = [part.split(" =>", 1) for part in value.split("; ")]
            assert all(len(c) == 2 for c in parts), f"{page}: a cheap marker is OLD => NEW; ...: {value}"
            cheap = tuple((old.strip(), new.strip()) for old, new in parts)
        line = text[: m.start()].count("\n") + 1
        found.append(
            Block(page, line, language, m[2], cheap, value if kind == "run-by" else None, value if kind == "file" else None)
        )
    return found


def pages() -> dict[str, list[Block]]:
    files = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    found = {}
    for f in files:
        name = f.relative_to(ROOT).as_posix()
        if b := blocks(f.read_text(encoding="utf-8"), name):
            found[name] = b
    return found


def commands(text: str) -> list[str]:
    """The shell commands of a block: continuation lines joined, comments and blank lines dropped,
    ``&&`` chains split."""
    joined = re.sub(r"\s*\\\n\s*", " ", text)
    lines = [re.sub(r"\s+#.*$", "", line).strip() for line in joined.splitlines()]
    return [part.strip() for line in lines if line and not line.startswith("#") for part in line.split(" && ")]


def argv(command: str) -> list[str]:
    """A command's words as bash gives them to the program (brace expansion included)."""
    out = subprocess.run(["bash", "-c", f"printf '%s\\0' {command}"], capture_output=True, text=True, check=True)
    return out.stdout.split("\0")[:-1]


def parses(words: list[str]) -> None:
    """``twsbr`` words parsed by the CLI's own Typer/click commands, without running anything: an
    unknown option, a missing value or a value of the wrong type fails here."""
    import typer

    from twsbr_gym.cli.main import app

    group = typer.main.get_command(app)
    ctx = group.make_context("twsbr", list(words[1:2]))
    command = group.get_command(ctx, words[1])
    assert command is not None, f"no command twsbr {words[1]}"
    command.make_context(words[1], list(words[2:]), parent=ctx)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    """A folder with a copy of the checkout's ``docs/`` and ``constraints.txt``, and ``.venv``
    the environment running the tests (what the README's set-up command makes)."""
    folder = tmp_path_factory.mktemp("newcomer")
    shutil.copytree(ROOT / "docs", folder / "docs")
    shutil.copy(ROOT / "constraints.txt", folder)
    (folder / ".venv").symlink_to(Path(sys.executable).parent.parent)
    return folder


def _environment(folder: Path) -> dict[str, str]:
    bin_dir = str(Path(sys.executable).parent)
    return {**os.environ, "PATH": bin_dir + os.pathsep + os.environ.get("PATH", ""), "MPLBACKEND": "Agg", "HOME": str(folder)}


def run_block(block: Block, folder: Path) -> None:
    env = _environment(folder)
    if block.language in PYTHON:
        if block.file:  # a file the page asks the reader to save; it runs as a script, too
            (folder / block.file).write_text(block.run_text)
        proc = subprocess.run([sys.executable, "-c", block.run_text], cwd=folder, env=env, capture_output=True, text=True)
        assert proc.returncode == 0, f"{block}: the Python block failed:\n{proc.stderr[-3000:]}"
        return
    documented = commands(block.text)
    for command in documented:
        words = argv(command)
        if Path(words[0]).name == "twsbr":
            parses(words)  # as written, whatever the cheap variant changes
    for command in commands(block.run_text):
        proc = subprocess.run(["bash", "-c", command], cwd=folder, env=env, capture_output=True, text=True)
        assert proc.returncode == 0, f"{block}: `{command}` exited {proc.returncode}:\n{proc.stderr[-3000:]}"


PAGES = pages()


def test_the_pages_hold_the_commands_a_newcomer_follows():
    assert {"README.md", "docs/index.md", "docs/evaluate.md", "docs/ppo.md", "docs/env.md"} <= set(PAGES)
    every = [b for page in PAGES.values() for b in page]
    assert sum(b.language in SHELL for b in every) >= 15 and sum(b.language in PYTHON for b in every) >= 8
    for b in every:
        for old, _ in b.cheap:
            assert old in b.text, f"{b}: the cheap marker replaces {old!r}, which the block does not hold"


def test_the_blocks_ci_runs_as_written_are_in_its_script():
    script = [line.replace(".venv/bin/", "").split() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    marked = [b for page in PAGES.values() for b in page if b.run_by]
    assert marked and all(b.run_by == ".ci/run" for b in marked)
    for b in marked:  # every step of the block is a line of the script (which may add quieter flags)
        for command in commands(b.text):
            words = command.replace(".venv/bin/", "").split()
            assert any(set(words) <= set(line) for line in script), f"{b}: {command} is not in .ci/run"


def test_the_parser_refuses_what_typer_refuses():
    parses(["twsbr", "evaluate", "--controller", "lqr", "--monte-carlo", "10"])
    with pytest.raises(Exception, match="No such option"):
        parses(["twsbr", "evaluate", "--no-such-option", "1"])
    with pytest.raises(Exception, match="valid integer"):
        parses(["twsbr", "evaluate", "--controller", "lqr", "--monte-carlo", "many"])
    assert argv("twsbr leaderboard a/{b,c}/r.json 'x y'") == ["twsbr", "leaderboard", "a/b/r.json", "a/c/r.json", "x y"]
    assert commands("a \\\n  --b 1  # note\n# only a comment\nc && d\n") == ["a --b 1", "c", "d"]
    (b,) = blocks("<!-- cheap: 1000 => 20; --x => --y -->\n```sh\ntwsbr a --x 1000\n```\n", "p.md")
    assert b.run_text == "twsbr a --y 20" + "\n" and b.line == 2


@pytest.mark.slow
@pytest.mark.parametrize("page", sorted(PAGES))
def test_every_command_block_of_the_page_runs(page, scratch, tmp_path):
    folder = tmp_path / "work"
    shutil.copytree(scratch, folder, symlinks=True)
    for block in PAGES[page]:
        if block.run_by is None:
            run_block(block, folder)
