"""The documentation's Python examples run as written, and its relative links resolve.

Every ```python block of README.md and of each docs/*.md page runs; the blocks of one page run in
order in one namespace, as a reader pasting them into one session would (a block may use what an
earlier block of the same page defined). A block is skipped only when the markdown marks it with
the HTML comment ``<!-- not run -->`` on the line (blank lines aside) before its opening fence.
Tracebacks name the markdown file and line.

Every relative link ``[text](path)`` or ``[text](path#anchor)`` in README.md, docs/*.md and
results/README.md must point to a file or folder inside the repository; an anchor into a markdown
file must name one of its headings (GitHub's slugs).
"""
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
LINKED_PAGES = [README, *DOCS, ROOT / "results" / "README.md"]

FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", flags=re.S | re.M)
NOT_RUN = re.compile(r"<!--\s*not run\s*-->\s*$")


def python_blocks(path: Path) -> list[tuple[int, str]]:
    """(first line number, code) of each ```python block not marked ``<!-- not run -->``."""
    text = path.read_text()
    blocks = []
    for match in FENCE.finditer(text):
        if match.group(1) != "python":
            continue
        if NOT_RUN.search(text[: match.start()].rstrip()):
            continue
        blocks.append((text.count("\n", 0, match.start(2)) + 1, match.group(2)))
    return blocks


def run_blocks(path: Path) -> None:
    namespace = {"__name__": f"doc_{path.stem}"}
    for line, code in python_blocks(path):
        # padded so that a traceback's line number is the markdown file's
        exec(compile("\n" * (line - 1) + code, str(path), "exec"), namespace)


def test_readme_python_blocks_run():
    assert python_blocks(README), "the README should hold at least one Python example"
    run_blocks(README)


@pytest.mark.parametrize("page", [p for p in DOCS if python_blocks(p)], ids=lambda p: p.name)
def test_docs_python_blocks_run(page):
    run_blocks(page)


def test_not_run_marker_skips_only_the_marked_block(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("<!-- not run -->\n```python\nraise SystemExit\n```\n\n```python\nx = 1\n```\n")
    assert python_blocks(page) == [(7, "x = 1\n")]


def _without_code(text: str) -> str:
    """The markdown with fenced blocks and inline code removed (links there are not links)."""
    return re.sub(r"`[^`\n]*`", "", FENCE.sub("", text))


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading.strip().lower())  # a link keeps its text
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for match in re.finditer(r"^#{1,6}\s+(.+?)\s*#*$", FENCE.sub("", path.read_text()), flags=re.M):
        slug = _slug(match.group(1))
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        out.add(slug if count == 0 else f"{slug}-{count}")
    return out


def relative_links(path: Path) -> list[str]:
    targets = re.findall(r"\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)", _without_code(path.read_text()))
    return [t for t in targets if not re.match(r"[a-z][a-z0-9+.-]*:", t, flags=re.I)]  # http:, mailto:, …


@pytest.mark.parametrize("page", LINKED_PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    links = relative_links(page)
    broken = []
    for link in links:
        target, _, anchor = link.partition("#")
        resolved = (page.parent / target).resolve() if target else page
        if resolved != ROOT and ROOT not in resolved.parents:
            broken.append(f"{link} (outside the repository)")
        elif not resolved.exists():
            broken.append(f"{link} (no such file)")
        elif anchor and resolved.suffix == ".md" and anchor not in anchors(resolved):
            broken.append(f"{link} (no heading with that anchor in {resolved.relative_to(ROOT)})")
    assert not broken, f"{page.relative_to(ROOT)}: broken links: {', '.join(broken)}"


def test_link_checker_sees_broken_links(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("# Title\n[ok](#title) [bad](#nope) [web](https://example.org) `[code](x.md)`\n")
    assert relative_links(page) == ["#title", "#nope"]
    assert anchors(page) == {"title"}
