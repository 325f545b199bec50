"""Griffe extension for the docs site: Sphinx cross-reference roles in the docstrings.

The code's docstrings write references the Sphinx way (``:func:`amplify```, ``:class:`~qirl_torch.QiRL```,
``:mod:`.fused```), which Markdown would show as the raw text ``:func: amplify``. This extension
rewrites each role, once the package is loaded, into an *optional* autorefs link: the name in code
font, linked to its API entry when that object is rendered on the site, plain code otherwise (an
optional reference never warns, so ``mkdocs build --strict`` is not made to fail by a reference
to an object the reference pages leave out, such as a private helper).

Name resolution, from the docstring's object: ``~a.b.c`` shows ``c``; ``.name`` is relative to
the module's package; ``name.rest`` resolves ``name`` in the object's scope (its members, its
module's members and imports) and appends ``rest``; a dotted name that resolves nowhere is taken
as a full path.

Loaded from mkdocs.yml (``extensions: [docs/_ext/sphinx_roles.py]``, resolved relative to that
file); not part of the installed package.
"""

from __future__ import annotations

import html
import re

import griffe

ROLE = re.compile(r":(?:py:)?(?P<role>func|meth|class|data|attr|mod|obj|exc|const):`(?P<tilde>~?)(?P<target>[^`<>]+?)`")


def _package_of(obj: griffe.Object) -> str:
    module = obj if obj.is_module else obj.module
    return module.path if module.is_init_module else (module.parent.path if module.parent else module.path)


def resolve(obj: griffe.Object, target: str) -> str | None:
    """The full path ``target`` names from ``obj``'s docstring, or ``None``."""
    if target.startswith("."):
        return _package_of(obj) + target
    first, _, rest = target.partition(".")
    scope = obj if obj.is_module or obj.is_class else obj.parent
    try:
        full = scope.resolve(first) if scope is not None else None
    except griffe.NameResolutionError:
        full = None
    if full is not None:
        return f"{full}.{rest}" if rest else full
    return target if rest else None


def rewrite(obj: griffe.Object, text: str) -> str:
    def sub(m: re.Match) -> str:
        target = m["target"].strip()
        shown = target.rsplit(".", 1)[-1] if m["tilde"] else target.lstrip(".")
        code = f"`{shown}`"  # a Markdown code span: its text is not parsed as Markdown
        full = resolve(obj, target)
        if full is None:
            return code
        return f'<autoref identifier="{html.escape(full, quote=True)}" optional>{code}</autoref>'

    return ROLE.sub(sub, text)


def _walk(obj: griffe.Object):
    yield obj
    for member in obj.members.values():
        if not member.is_alias:
            yield from _walk(member)


class SphinxRoles(griffe.Extension):
    """Rewrite Sphinx roles in every docstring of a loaded package (see the module docstring)."""

    def on_package(self, *, pkg: griffe.Module, **kwargs) -> None:
        for obj in _walk(pkg):
            if obj.docstring is not None and ":" in obj.docstring.value:
                obj.docstring.value = rewrite(obj, obj.docstring.value)
