"""Text for people: a docstring as a command's ``--help`` shows it.

The modules' docstrings are written for Sphinx-style readers (``literal``, :mod:`sabench.x`);
a terminal shows that markup as noise. :func:`plain` turns it into the Markdown-like text the
README uses (`literal`, sabench.x). It imports nothing but the standard library, so a command
can build its help before anything heavy is imported.
"""

from __future__ import annotations

import re

#: ``:role:`target``` (Sphinx cross-references): the target, or the text of ``text <target>``.
_ROLE = re.compile(r":(?:py:)?(?:mod|func|class|meth|attr|data|obj|exc|ref|doc):`~?([^`]*)`")
#: ``literal`` (reStructuredText's inline literal).
_LITERAL = re.compile(r"``([^`]+)``")
#: **strong** (bold, in reStructuredText and Markdown alike).
_STRONG = re.compile(r"\*\*([^*\n]+)\*\*")


def _role_text(match: re.Match[str]) -> str:
    target = match.group(1)
    named = re.fullmatch(r"(.*?)\s*<[^>]*>", target)
    return named.group(1) if named else target


def plain(doc: str | None) -> str:
    """``doc`` without reStructuredText markup: roles become their target, double backquotes
    single ones (``"``a``"`` -> ``"`a`"``), bold its text, and a trailing ``::`` a colon.

    Args:
        doc: A docstring (None gives "").

    Returns:
        The text, otherwise unchanged (line breaks kept, for ``RawDescriptionHelpFormatter``).
    """
    if not doc:
        return ""
    text = _ROLE.sub(_role_text, doc)
    text = _LITERAL.sub(r"`\1`", text)
    text = _STRONG.sub(r"\1", text)
    return re.sub(r"(\S)::$", r"\1:", text, flags=re.MULTILINE)
