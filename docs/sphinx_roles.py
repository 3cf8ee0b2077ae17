"""Griffe extension: the docstrings' cross-references as links of the site, and the config
fields' descriptions as their docstrings.

flatfloor's docstrings (numpydoc) refer to other objects with roles such as
``:class:`~flatfloor.config.Config``` or ``:func:`load_config```. This extension turns each
into a link to the object's entry in the API reference: a name is looked up as written, then
in the class and the module of the docstring. A reference to an object the reference does
not show is rendered as code, without a link (and without a warning). A field of a config
section declared with ``Field(..., description="…")`` gets that description as its docstring.
"""

from __future__ import annotations

import ast
import re
from typing import Any

import griffe

_ROLE = re.compile(
    r":(?:py:)?(?:class|func|meth|attr|data|mod|obj|exc|const|ref):`(~)?([A-Za-z_][\w.]*)(\(\))?`"
)


def _field_description(obj: griffe.Object) -> str | None:
    """The ``description`` of a config field declared ``name: T = Field(..., description=…)``."""
    value = getattr(obj, "value", None)
    if not isinstance(value, griffe.ExprCall) or str(value.function) != "Field":
        return None
    for argument in value.arguments:
        if isinstance(argument, griffe.ExprKeyword) and argument.name == "description":
            try:
                text = ast.literal_eval(str(argument.value))
            except (ValueError, SyntaxError):
                return None
            return text if isinstance(text, str) else None
    return None


_ITEM_SECTIONS = {"parameters", "other parameters", "attributes", "returns", "yields",
                  "raises", "warns", "receives"}
_ITEM = re.compile(r"^(\S[^:]*?) : (.+)$")


def _numpydoc_items(text: str) -> str:
    """flatfloor's docstrings write an item of a numpydoc section on one line, ``name :
    what it is`` (the description where numpydoc has the type), and continue it indented:
    each such line becomes the name, then the description indented under it."""
    lines = text.splitlines()
    out: list[str] = []
    section = None
    for i, line in enumerate(lines):
        following = lines[i + 1] if i + 1 < len(lines) else ""
        if line.strip() and set(following.strip()) == {"-"} and not line.startswith(" "):
            section = line.strip().lower()
        m = _ITEM.match(line) if section in _ITEM_SECTIONS else None
        if m:
            out += [m.group(1), "    " + m.group(2)]
        else:
            out.append(line)
    return "\n".join(out)


def _doctest_blocks(text: str) -> str:
    """Lines of an interactive session (``>>>``) as a fenced code block."""
    out: list[str] = []
    in_block = False
    for line in text.splitlines():
        session = line.startswith((">>>", "... "))
        if session and not in_block:
            out.append("```pycon")
        elif not session and in_block:
            out.append("```")
        in_block = session
        out.append(line)
    if in_block:
        out.append("```")
    return "\n".join(out)


_LITERAL = re.compile(r"(\S)::$", re.MULTILINE)


class SphinxRoles(griffe.Extension):
    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs: Any) -> None:
        # once the whole package is loaded, so that every name can be looked up
        self._visit(pkg, loader)

    def _visit(self, obj: griffe.Object, loader: griffe.GriffeLoader) -> None:
        if obj.docstring is None and obj.is_attribute:
            description = _field_description(obj)
            if description:
                obj.docstring = griffe.Docstring(description, parent=obj)
        if obj.docstring is not None:
            self._rewrite(obj, loader)
        for member in obj.members.values():
            if not member.is_alias:
                self._visit(member, loader)

    def _rewrite(self, obj: griffe.Object, loader: griffe.GriffeLoader) -> None:
        scopes = [s for s in (obj, obj.parent, obj.module) if s is not None]

        def resolve(name: str) -> str:
            for path in [name] + [f"{s.path}.{name}" for s in scopes]:
                try:
                    loader.modules_collection.get_member(path)
                except (KeyError, ValueError, AttributeError, griffe.AliasResolutionError):
                    continue
                return path
            return name

        def link(m: re.Match[str]) -> str:
            name = m.group(2)
            title = (name.rsplit(".", 1)[-1] if m.group(1) else name) + (m.group(3) or "")
            return f'<autoref identifier="{resolve(name)}" optional><code>{title}</code></autoref>'

        text = _numpydoc_items(_doctest_blocks(_ROLE.sub(link, obj.docstring.value)))
        # reST's "text::" before a literal block: the block is already one in Markdown
        obj.docstring.value = _LITERAL.sub(r"\1:", text)
