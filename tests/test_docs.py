"""The docs hold together: links resolve, pages stay short, nothing is dated by work period.

README.md and every page under docs/ are checked: each relative link (and image) must
name an existing file, and each ``#anchor`` a heading of that file under GitHub's
anchor rules; no page is longer than 400 lines unless its first lines say why; and no
tracked text file dates its content by a numbered session.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MAX_LINES = 400
ORDINALS = (
    "first",
    "second",
    "third",
    "fourth",
    "fifth",
    "sixth",
    "seventh",
    "eighth",
    "ninth",
    "tenth",
)
SESSION = re.compile(rf"({'|'.join(ORDINALS)}) session", re.IGNORECASE)
"""What ``git grep -i -E "(first|...|tenth) session"`` finds."""

_FENCE = re.compile(r"^ {0,3}(```|~~~)")
_CODE_SPAN = re.compile(r"(`+)(?:(?!\1).)+?\1")
_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\[\]]*\])*\]\(\s*<?([^)\s>]*)>?(?:\s+\"[^\"]*\")?\s*\)")
_REFERENCE = re.compile(r"^ {0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s.*)?$")
_HEADING = re.compile(r"^ {0,3}(#{1,6})\s+(.*?)\s*#*\s*$")
_EXTERNAL = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")


def dated_by_session(text: str) -> bool:
    """Whether SESSION matches the text: the same test, without running a regex
    over every position of a long line (a minified script's)."""
    lowered = text.lower()
    at = lowered.find(" session")
    while at != -1:
        if lowered.endswith(ORDINALS, 0, at):
            return True
        at = lowered.find(" session", at + 1)
    return False


def doc_pages() -> list[Path]:
    """README.md, scripts/README.md and every Markdown page under docs/."""
    return [
        ROOT / "README.md",
        ROOT / "scripts" / "README.md",
        *sorted((ROOT / "docs").rglob("*.md")),
    ]


def prose_lines(text: str) -> list[str]:
    """The lines outside fenced code blocks, with inline code spans blanked."""
    lines, fenced = [], False
    for line in text.splitlines():
        if _FENCE.match(line):
            fenced = not fenced
            lines.append("")
            continue
        lines.append("" if fenced else _CODE_SPAN.sub("", line))
    return lines


def links(text: str) -> list[str]:
    """The targets of the inline and reference-style links (and images) of a page."""
    found = []
    for line in prose_lines(text):
        found += _LINK.findall(line)
        reference = _REFERENCE.match(line)
        if reference:
            found.append(reference.group(1))
    return found


def github_anchor(heading: str) -> str:
    """The anchor GitHub gives a heading: its text lowercased, punctuation but '-'
    and '_' dropped, spaces turned into '-'."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link: its text
    text = re.sub(r"<[^>]+>", "", text).replace("`", "").lower()
    text = "".join(c for c in text if c.isalnum() or c in "-_ ")
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """Every anchor a page's headings give, duplicates numbered as GitHub does."""
    seen: dict[str, int] = {}
    result = set()
    fenced = False
    for line in path.read_text(encoding="utf-8").splitlines():
        if _FENCE.match(line):
            fenced = not fenced
        heading = None if fenced else _HEADING.match(line)
        if heading is None:
            continue
        anchor = github_anchor(heading.group(2))
        count = seen.get(anchor, 0)
        seen[anchor] = count + 1
        result.add(anchor if count == 0 else f"{anchor}-{count}")
    return result


def broken_links(page: Path) -> list[str]:
    """The relative links of a page that name no file, or no heading of it."""
    broken = []
    for target in links(page.read_text(encoding="utf-8")):
        if not target or _EXTERNAL.match(target) or target.startswith("//"):
            continue
        path_part, _, anchor = target.partition("#")
        resolved = (page.parent / path_part).resolve() if path_part else page
        if not resolved.exists():
            broken.append(f"{target}: no such file")
        elif anchor and resolved.suffix == ".md" and anchor not in anchors(resolved):
            broken.append(f"{target}: no heading #{anchor} in {resolved.name}")
    return broken


def too_long(page: Path) -> bool:
    """Whether a page is over MAX_LINES lines without saying, in its first five,
    why it is longer than that."""
    lines = page.read_text(encoding="utf-8").splitlines()
    return len(lines) > MAX_LINES and "longer than" not in " ".join(lines[:5])


def test_every_relative_link_resolves():
    problems = [
        f"{page.relative_to(ROOT)}: {problem}"
        for page in doc_pages()
        for problem in broken_links(page)
    ]
    assert not problems, "\n".join(problems)


def test_no_page_is_long_without_saying_why():
    long_pages = [str(page.relative_to(ROOT)) for page in doc_pages() if too_long(page)]
    assert not long_pages, f"over {MAX_LINES} lines, with no reason: {long_pages}"


def test_no_tracked_text_is_dated_by_session():
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=False)
    if listed.returncode != 0:
        pytest.skip("not a git checkout")
    dated = []
    for name in listed.stdout.decode().split("\0"):
        path = ROOT / name
        if not name or not path.is_file():
            continue
        with path.open("rb") as file:
            if b"\0" in file.read(8192):
                continue  # binary
        text = path.read_text(encoding="utf-8", errors="replace")
        if not dated_by_session(text):
            continue
        dated += [
            f"{name}:{number}: {line.strip()}"
            for number, line in enumerate(text.splitlines(), 1)
            if dated_by_session(line)
        ]
    assert not dated, "\n".join(dated)


@pytest.mark.parametrize(
    ("heading", "anchor"),
    [
        ("Speed (`prefevo bench`)", "speed-prefevo-bench"),
        (
            "v2: a smaller arena, where the premise held",
            "v2-a-smaller-arena-where-the-premise-held",
        ),
        (
            "The candidate worlds (`experiments/worlds/*.toml`)",
            "the-candidate-worlds-experimentsworldstoml",
        ),
        ('4. Handing over (`combine = "handover"`)', "4-handing-over-combine--handover"),
        ("The paper's open choices, measured on v2", "the-papers-open-choices-measured-on-v2"),
        ("snake_case and a [link](x.md)", "snake_case-and-a-link"),
    ],
)
def test_github_anchor(heading, anchor):
    assert github_anchor(heading) == anchor


def test_the_checks_can_fail(tmp_path):
    """A broken link, a missing heading, a long page and a dated line are each found."""
    (tmp_path / "other.md").write_text("# Present\n", encoding="utf-8")
    page = tmp_path / "page.md"
    page.write_text(
        "# Title\n\n[ok](other.md#present) [ok](#title) [web](https://example.org)\n"
        "[gone](missing.md) [no heading](other.md#absent) [self](#nowhere)\n"
        "`[in code](missing-too.md)`\n\n```\n[fenced](missing-three.md)\n```\n",
        encoding="utf-8",
    )
    assert broken_links(page) == [
        "missing.md: no such file",
        "other.md#absent: no heading #absent in other.md",
        "#nowhere: no heading #nowhere in page.md",
    ]
    long_page = tmp_path / "long.md"
    long_page.write_text("# Long\n" + "text\n" * MAX_LINES, encoding="utf-8")
    assert too_long(long_page)
    long_page.write_text(
        "# Long\n\nThis page is longer than 400 lines: one table.\n" + "text\n" * MAX_LINES,
        encoding="utf-8",
    )
    assert not too_long(long_page)
    assert not too_long(page)
    # the dated phrases are split in two, or this file would be found dated itself
    for text in (
        "As measured in the Third" + " Session",
        "a person's sessions, the first of them",
        "second  session",
        "the fifth" + " session.",
        "firstsession",
    ):
        assert dated_by_session(text) == bool(SESSION.search(text)), text
    assert dated_by_session("As measured in the Third" + " Session")


def test_every_script_is_listed_with_what_it_reproduces():
    """scripts/README.md has a row for every script under scripts/."""
    listed = (ROOT / "scripts" / "README.md").read_text(encoding="utf-8")
    missing = [
        p.name for p in sorted((ROOT / "scripts").glob("*.py")) if f"`{p.name}`" not in listed
    ]
    assert not missing, f"scripts/README.md does not list {missing}"


_SOURCE_PATH = re.compile(r"src/prefevo/[\w/.-]*[\w]")


def test_every_source_path_the_docs_name_exists():
    """A path under src/prefevo/ named in README.md, scripts/README.md, docs/ or the
    changelog names a file or folder that exists (the layout moves; the docs must move
    with it)."""
    missing = []
    for page in [*doc_pages(), ROOT / "CHANGELOG.md"]:
        for found in _SOURCE_PATH.findall(page.read_text(encoding="utf-8")):
            if not (ROOT / found).exists():
                missing.append(f"{page.relative_to(ROOT)}: {found}")
    assert missing == []
