"""The README as the entry (issue 23): short, its links and pointers valid, the
environment card written once, the quick start working."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

from ftc_gym import regimes
from ftc_gym.env import FTCMecanumEnv

REPO = Path(__file__).parents[1]
README = REPO / "README.md"
PAGES = [README, *sorted((REPO / "docs").glob("*.md")), REPO / "benchmarks" / "README.md"]
CARD = "The environment card: `FTCMecanum-v0`"

_FENCE = re.compile(r"^```.*?^```[^\n]*$", re.DOTALL | re.MULTILINE)
_LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def prose(text: str) -> str:
    """``text`` without fenced code blocks and inline code spans."""
    return re.sub(r"`[^`\n]*`", "", _FENCE.sub("", text))


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to '-'."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def headings(path: Path) -> list[str]:
    """The markdown headings of ``path`` (outside code blocks), in order."""
    text = _FENCE.sub("", path.read_text())
    return [m.group(1) for m in re.finditer(r"^#{1,6} +(.+?) *$", text, re.MULTILINE)]


def anchors(path: Path) -> set[str]:
    """Every heading anchor of ``path``, repeated headings numbered as GitHub does."""
    seen: dict[str, int] = {}
    out = set()
    for h in headings(path):
        s = slug(h)
        out.add(s if s not in seen else f"{s}-{seen[s]}")
        seen[s] = seen.get(s, 0) + 1
    return out


def relative_links(path: Path) -> list[str]:
    """The link and image targets of ``path`` that are not URLs."""
    targets = _LINK.findall(prose(path.read_text()))
    return [t for t in targets if not re.match(r"[a-z]+:", t)]


def test_readme_is_short() -> None:
    n = len(README.read_text().splitlines())
    assert n <= 250, f"README.md has {n} lines; the entry holds at most 250"


def test_readme_starts_with_the_two_set_up_commands() -> None:
    first_block = _FENCE.search(README.read_text())
    assert first_block is not None
    commands = [ln.split("#")[0].strip() for ln in first_block.group().splitlines()[1:-1]]
    assert commands == ["make reproduce", "make test"]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_every_relative_link_resolves(page: Path) -> None:
    broken = []
    for target in relative_links(page):
        file, _, anchor = target.partition("#")
        dest = (page.parent / file).resolve() if file else page
        if not dest.exists():
            broken.append(f"{target}: no file {dest}")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(f"{target}: no heading #{anchor} in {dest.name}")
    assert not broken, f"{page.name}: " + "; ".join(broken)


def test_readme_links_every_docs_page() -> None:
    linked = {(README.parent / t.partition("#")[0]).resolve() for t in relative_links(README)}
    pages = {p.resolve() for p in (REPO / "docs").glob("*.md")} - {
        (REPO / "docs" / "benchmark_rl.md").resolve()  # linked from docs/rl.md
    }
    assert pages <= linked, f"not linked from README.md: {sorted(p.name for p in pages - linked)}"


def test_the_environment_card_is_written_once() -> None:
    assert CARD in headings(README)
    for doc in (FTCMecanumEnv.__doc__, regimes.__doc__):
        assert doc is not None
        assert "The environment card: FTCMecanum-v0" in " ".join(doc.split())
        # the card's contents are not copied: its regime table, rewards and info lists
        for entry in ("log_var_thetadot", "lookahead_y_body", "off_field", "final_position"):
            assert entry not in doc, entry


def test_source_pointers_name_readme_sections() -> None:
    """Every ``the README's "Section"`` in the package names a README heading."""
    names = headings(README)
    missing = []
    for path in sorted([*(REPO / "ftc_gym").rglob("*.py"), *(REPO / "agents").rglob("*.py")]):
        text = " ".join(path.read_text().split())
        for section in re.findall(r"README's \"([^\"]+)\"", text):
            if not any(h.startswith(section) for h in names):
                missing.append(f"{path.relative_to(REPO)}: {section!r}")
    assert not missing


def test_readme_quick_start_runs() -> None:
    text = README.read_text()
    quick = text[text.index("## Quick start") :]
    code = re.search(r"^```python\n(.*?)^```", quick, re.DOTALL | re.MULTILINE)
    assert code is not None
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code.group(1), "README.md quick start", "exec"), {})
    rows = [line.split() for line in out.getvalue().splitlines()]
    assert [r[:3] for r in rows] == [[str(s), "goal", "True"] for s in range(3)]
    assert all(0.0 < float(r[3]) < 3.0 for r in rows)  # rmse_xy (in)
