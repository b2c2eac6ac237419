"""Griffe extension for the API reference: Sphinx cross-reference roles in docstrings as code spans.

Some docstrings name objects the Sphinx way (``:class:`~grare_sim.errors.ActionError```), which
mkdocstrings would print as written. ``mkdocs.yml`` loads this file, which rewrites each role as a
Markdown code span (```ActionError``` for the ``~`` form, the full path otherwise).
"""

from __future__ import annotations

import re

import griffe

ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|data|attr|exc|obj|const):`(~?)([^`]+)`")


def plain(text: str) -> str:
    """``text`` with every Sphinx role replaced by a code span."""
    return ROLE.sub(lambda m: f"`{m.group(2).rsplit('.', 1)[-1] if m.group(1) else m.group(2)}`", text)


class SphinxRoles(griffe.Extension):
    def on_instance(self, *, obj, **kwargs) -> None:
        if obj.docstring is not None and ":`" in obj.docstring.value:
            obj.docstring.value = plain(obj.docstring.value)
