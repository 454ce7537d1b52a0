"""docs/paper.md maps the paper to the code: every listed file still carries its tag, every listed
test still exists."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _rows():
    for line in (ROOT / "docs" / "paper.md").read_text().splitlines():
        if line.startswith("| eq") or line.startswith("| alg") or line.startswith("| table"):
            # "\|" is a pipe inside a cell
            yield [cell.strip() for cell in re.split(r"(?<!\\)\|", line.strip("|"))]


def test_every_tagged_file_keeps_its_tag_and_every_test_exists():
    rows = list(_rows())
    assert len(rows) >= 10
    for paper, _, code, test in rows:
        for path, tag in re.findall(r"`([\w/]+\.py)` \(`(# [^`]+)`", code):
            assert tag in (ROOT / path).read_text(), f"{paper}: {path} lost its tag {tag!r}"
        if test != "–":
            file, name = test.strip("`").split("::")
            assert f"def {name}(" in (ROOT / file).read_text(), f"{paper}: {test} does not exist"
