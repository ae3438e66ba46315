"""The docs' cross-references: every `file.md#anchor` link in docs/ and the README names a
heading that exists (GitHub's anchor rules), and every linked file exists."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
LINK = re.compile(r"\]\(([\w\-./]*\.md)?(?:#([\w\-]+))?\)")


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to dashes."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    return {slug(m.group(1)) for m in re.finditer(r"^#+ (.+)$", page.read_text(), re.M)}


def test_every_markdown_link_and_anchor_resolves():
    bad, checked = [], 0
    for page in PAGES:
        for m in LINK.finditer(page.read_text()):
            target, anchor = m.group(1), m.group(2)
            if target is None and anchor is None:
                continue
            checked += 1
            dest = (page.parent / target).resolve() if target else page
            if not dest.is_file():
                bad.append(f"{page.name}: {target} does not exist")
            elif anchor and anchor not in anchors(dest):
                bad.append(f"{page.name}: {target or ''}#{anchor} names no heading")
    assert not bad, "\n".join(bad)
    assert checked > 20  # the pattern finds the docs' links (not a test that cannot fail)


def test_the_anchor_rule_matches_a_known_heading():
    assert slug("Session 20: the averaged actor's rate (the default stays)") == "session-20-the-averaged-actors-rate-the-default-stays"
