"""Every Python snippet of README.md and docs/*.md runs, as a reader would run it, so none goes stale.

A page's ```python blocks run in order in one namespace (a page reads as one session), in a scratch
folder where ``examples/`` is the repository's. What a snippet needs that a reader has on the bench but
a test machine has not (a serial port, a calibration file) is made by an HTML comment just before it:

    <!-- snippet-setup
    port = start_a_simulated_arm()
    -->

which the rendered page does not show; ``<!-- snippet-teardown … -->`` runs after the page's last
block, also when a block failed.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_BLOCK = re.compile(
    r"<!--\s*snippet-(?P<kind>setup|teardown)\s*\n(?P<hidden>.*?)-->|^```python[ \t]*\n(?P<code>.*?)^```",
    re.M | re.S,
)


def _pages() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def snippets(text: str) -> list[tuple[str, int, str]]:
    """``(kind, line, code)`` of a page in order; kind is ``setup``, ``teardown`` or ``python``."""
    out = []
    for m in _BLOCK.finditer(text):
        line = text.count("\n", 0, m.start()) + 1
        if m.group("code") is not None:
            out.append(("python", line + 1, m.group("code")))
        else:
            out.append((m.group("kind"), line + 1, m.group("hidden")))
    return out


_PAGES = [p for p in _pages() if any(k == "python" for k, _, _ in snippets(p.read_text(encoding="utf-8")))]


def test_the_collector_finds_blocks_and_hidden_setup() -> None:
    page = "text\n<!-- snippet-setup\nx = 1\n-->\n```python\ny = x + 1\n```\n```sh\nnot python\n```\n"
    assert snippets(page) == [("setup", 3, "x = 1\n"), ("python", 6, "y = x + 1\n")]
    assert len(_PAGES) >= 5, "the collector found too few pages with Python snippets"


@pytest.mark.parametrize("page", _PAGES, ids=[str(p.relative_to(ROOT)) for p in _PAGES])
def test_every_snippet_of_the_page_runs(page: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "examples").symlink_to(ROOT / "examples")
    namespace: dict = {"__name__": "__snippet__"}
    blocks = snippets(page.read_text(encoding="utf-8"))
    teardown = [(line, code) for kind, line, code in blocks if kind == "teardown"]
    try:
        for kind, line, code in blocks:
            if kind == "teardown":
                continue
            try:
                exec(compile(code, f"{page.name}:{line}", "exec"), namespace)  # noqa: S102 - the docs' own code
            except Exception as err:
                pytest.fail(
                    f"{page.relative_to(ROOT)}:{line}: the snippet fails: {type(err).__name__}: {err}"
                )
    finally:
        for line, code in teardown:
            exec(compile(code, f"{page.name}:{line}", "exec"), namespace)  # noqa: S102
