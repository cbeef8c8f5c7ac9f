"""Help texts of the command line: plain text, whatever markup the docstrings they come from carry.

Module docstrings of :mod:`safeopt.cli` use reStructuredText (double backquotes, Sphinx roles) for the
API site; :func:`plain` turns them into what a terminal should show.
"""

from __future__ import annotations

import re

__all__ = ["plain"]

_ROLE = re.compile(r":[a-z]+:`~?([^`]+)`")


def plain(text: str) -> str:
    """``text`` without reST markup: ``:func:`~a.b``` -> ``a.b``, double backquotes dropped."""
    return _ROLE.sub(r"\1", text or "").replace("``", "")
