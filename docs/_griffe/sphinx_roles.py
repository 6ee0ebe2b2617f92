"""A griffe extension for the documentation site: the docstrings' Sphinx roles
(``:class:`~a.b.C```, ``:func:`f```, ``:mod:`m``` …) rendered as code spans, the way the
reader of the source sees them (``~`` keeps the last name only, as Sphinx does)."""

from __future__ import annotations

import re
from typing import Any

import griffe

ROLE = re.compile(r":(?:mod|class|func|meth|attr|data|exc|obj):`(~?)([^`]+)`")


def plain(text: str) -> str:
    """Every Sphinx role in ``text`` as a code span."""
    return ROLE.sub(lambda m: f"`{m.group(2).rsplit('.', 1)[-1] if m.group(1) else m.group(2)}`",
                    text)


class SphinxRoles(griffe.Extension):
    def on_object(self, *, obj: griffe.Object, loader: griffe.GriffeLoader, **kwargs: Any) -> None:
        if obj.docstring is not None:
            obj.docstring.value = plain(obj.docstring.value)
