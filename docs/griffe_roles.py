"""A griffe extension for the docs build: Sphinx roles in docstrings as mkdocstrings links.

The docstrings are numpydoc, which cross-references with Sphinx roles (``:class:`Plant```,
``:func:`~sim.roads.make_road```); mkdocstrings renders Markdown and would print the roles as
text. This rewrites each role to an optional autorefs link: a link where the target is on a
page of the site, plain code where it is not (the standard library, a module not in the
reference), never a warning; and a paragraph's closing ``::`` before a literal block to ``:``.
Hand-written: no maintained griffe extension does this; it is a regular expression and griffe's
own name resolution.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|data|attr|exc|obj|const):"
                   r"`(~?)([\w.]+)(\(\))?`")

#: reStructuredText's ``text::`` before an indented block: Markdown needs only the indent.
_LITERAL = re.compile(r"(?<=\S)::\n\n")


def _target(obj: griffe.Object, name: str) -> str:
    head, _, rest = name.partition(".")
    scope: Any = obj if obj.is_class or obj.is_module else obj.parent
    while scope is not None:
        try:
            full = str(scope.resolve(head))
        except (griffe.NameResolutionError, AttributeError):
            scope = scope.parent
            continue
        return f"{full}.{rest}" if rest else full
    return name


def _rewrite(obj: griffe.Object, text: str) -> str:
    def link(m: re.Match[str]) -> str:
        short, name, call = m.group(1), m.group(2), m.group(3) or ""
        title = name.rsplit(".", 1)[-1] if short else name
        return (f'<autoref identifier="{_target(obj, name)}" optional>'
                f"<code>{title}{call}</code></autoref>")

    return _LITERAL.sub(":\n\n", _ROLE.sub(link, text))


class SphinxRoles(griffe.Extension):
    """Rewrite the roles of every docstring in a package once it is loaded."""

    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs: Any) -> None:
        """Walk ``pkg`` and rewrite each docstring's roles."""
        stack: list[griffe.Object] = [pkg]
        while stack:
            obj = stack.pop()
            if obj.docstring is not None:
                obj.docstring.value = _rewrite(obj, obj.docstring.value)
            stack.extend(m for m in obj.members.values() if isinstance(m, griffe.Object))
