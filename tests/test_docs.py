"""The documentation a newcomer reads: a short front page, contents that resolve, every make
target listed, numbers that come from the committed runs, and no text about the project's own
history."""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
#: The comment above the front page's table, naming the committed file its numbers come from.
NUMBERS = re.compile(r"<!-- numbers from (\S+) -->\n")
#: Texts for users: the front page, the docs, the examples' page.
USER_TEXTS = [README, *DOCS, ROOT / "examples" / "README.md"]


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[`*]", "", heading.strip().lower())  # GitHub keeps underscores
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def _headings(text: str) -> set[str]:
    body = re.sub(r"```.*?```", "", text, flags=re.DOTALL)  # no headings inside code blocks
    return {_slug(h) for h in re.findall(r"^#{1,6} (.+)$", body, flags=re.MULTILINE)}


def test_the_front_page_is_short() -> None:
    size = len(README.read_bytes())
    assert size < 15_000, f"README.md is {size} bytes; move detail into docs/"


@pytest.mark.parametrize("page", [README, *DOCS], ids=lambda p: p.name)
def test_every_page_has_contents_whose_links_resolve(page: Path) -> None:
    text = page.read_text()
    assert "\n## Contents\n" in text, f"{page.name} has no '## Contents'"
    anchors = _headings(text)
    links = re.findall(r"\]\(#([^)]+)\)", text)
    assert links, f"{page.name}: its contents link to no section"
    missing = [a for a in links if a not in anchors]
    assert not missing, f"{page.name}: links to no heading: {missing}"


def test_links_between_pages_resolve() -> None:
    for page in USER_TEXTS:
        for target in re.findall(r"\]\(([^)#:\s]+\.md)(?:#([^)]+))?\)", page.read_text()):
            path, anchor = target
            dest = (page.parent / path).resolve()
            assert dest.exists(), f"{page.name} links to {path}, which does not exist"
            if anchor:
                assert anchor in _headings(dest.read_text()), f"{page.name}: {path}#{anchor}"


def test_the_front_page_names_every_make_target() -> None:
    targets = re.findall(r"^([a-zA-Z_-]+):.*## ", (ROOT / "Makefile").read_text(), re.MULTILINE)
    text = README.read_text()
    missing = [t for t in targets if f"make {t}" not in text and f"`{t}`" not in text]
    assert not missing, f"README.md does not name make target(s) {missing}"


def _cell(row: pd.Series, metric: str) -> str:
    return "{:.3g} [{:.3g}, {:.3g}]".format(
        *(row[f"{metric}_{part}"] for part in ("mean", "lo", "hi"))
    )


def test_the_front_page_table_is_the_committed_run() -> None:
    """The one-table result is read from the committed report's CSV, cell for cell."""
    text = README.read_text()
    found = NUMBERS.search(text)
    assert found, "README.md has no '<!-- numbers from ... -->' table"
    summary = pd.read_csv(ROOT / found.group(1))
    lines = text[found.end() :].split("\n")
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    assert header == [
        "controller",
        "radius",
        "agent collisions per episode",
        "time to destination (steps)",
        "decision CPU (µs/step)",
    ]
    rows = []
    for line in lines[2:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    expected = [
        [
            str(r["controller"]),
            str(int(r["radius"])),
            _cell(r, "collisions_agent"),
            _cell(r, "time_to_destination"),
            _cell(r, "decision_cpu_us_per_step"),
        ]
        for _, r in summary.iterrows()
    ]
    assert rows == expected


#: Phrases of the project's history or of its to-do list, which a user's page has no use for.
HISTORY = [
    r"\bissue \d+",
    r"\bthe issue's\b",
    r"\bbefore \(commit",
    r"\|\s*target\s*\|",
    r"\(targets?\b",
    r"\btargets? (?:of|is|are|was|were|missed)\b",
    r"\btarget: ",
    r"\b(?:its|both) targets?\b",
    r"\bold defaults\b",
]


@pytest.mark.parametrize("page", USER_TEXTS, ids=lambda p: p.name)
def test_no_user_text_speaks_of_the_project_s_history(page: Path) -> None:
    text = page.read_text()
    hits = [m.group(0) for pattern in HISTORY for m in re.finditer(pattern, text, re.IGNORECASE)]
    assert not hits, f"{page.name}: {hits[:5]}"


def test_make_help_speaks_of_what_targets_run() -> None:
    helps = re.findall(r"^[a-zA-Z_-]+:.*## (.*)$", (ROOT / "Makefile").read_text(), re.MULTILINE)
    hits = [h for h in helps for p in HISTORY if re.search(p, h, re.IGNORECASE)]
    assert not hits, hits


def test_what_the_front_page_says_of_make_run_is_the_committed_run() -> None:
    """`make run`'s 100 episodes are the first 100 of the committed 500 (same seed): the blind
    mean the front page quotes for them is read from the committed episodes."""
    episodes = pd.read_csv(
        ROOT
        / "baselines"
        / "controllers"
        / "controller=game,episodes=500,radius=0"
        / "episodes.csv.xz"
    )
    first = episodes.sort_values("episode").head(100)
    quoted = f"{first['collisions_agent'].mean():.2g} agent collisions"
    assert f"blind, its 100 episodes average {quoted}" in " ".join(README.read_text().split())
