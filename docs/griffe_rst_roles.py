"""A griffe extension for the docs build: rgmt's docstrings use Sphinx roles, the site is Markdown.

``:class:`~rgmt.envs.G1TrackingEnv``` becomes a link to the object's API entry when the site
documents it and plain code otherwise (an *optional* autorefs reference, so an object the site
does not document never breaks ``mkdocs build --strict``). A role's relative target is looked up
from the docstring's module. A line ending in ``::`` (a reStructuredText literal block) ends in
``:`` instead; the indented block below it renders as code in Markdown too. A page named in
a docstring as ````docs/results/cpu-preset.md```` becomes a link to that page when it exists (MkDocs
then checks the link like any other).
"""

from __future__ import annotations

import re
from pathlib import Path

import griffe

_ROLE = re.compile(r":(?:py:)?(class|func|meth|mod|data|attr|obj|exc):`(~?)([^`<>]+?)`")
_LITERAL = re.compile(r"(\S)::[ \t]*$", re.MULTILINE)
_PAGE = re.compile(r"``docs/([\w/.-]+?)\.md(#[\w-]+)?``")
_DOCS = Path(__file__).resolve().parent


_EXTERNAL = {"rgmt", "torchrl", "tensordict", "torch", "gymnasium", "mujoco", "mujoco_warp", "numpy", "onnxruntime"}


def _resolve(obj: griffe.Object, target: str) -> str:
    """The full path of a role's target, looked up as Python would from where the docstring is."""
    if target.startswith("."):  # Sphinx's module-relative form
        return f"{obj.module.path}.{target.lstrip('.')}"
    first, _, rest = target.partition(".")
    if first in _EXTERNAL:
        return target
    scope = obj if obj.kind in (griffe.Kind.CLASS, griffe.Kind.MODULE) else obj.parent
    while scope is not None:
        member = scope.members.get(first)
        if member is not None:
            base = member.target_path if member.is_alias else member.path
            return f"{base}.{rest}" if rest else base
        scope = scope.parent
    return f"{obj.module.path}.{target}"


def _rewrite(obj: griffe.Object, text: str) -> str:
    def role(match: re.Match) -> str:
        _, tilde, target = match.groups()
        target = target.strip().rstrip("()")
        label = target.rsplit(".", 1)[-1] if tilde else target.lstrip(".")
        return f'<autoref identifier="{_resolve(obj, target)}" optional><code>{label}</code></autoref>'

    def page(match: re.Match) -> str:
        path, anchor = match.group(1), match.group(2) or ""
        if not (_DOCS / f"{path}.md").is_file():
            return match.group(0)
        url = f"../{path}.md{anchor}"  # relative to docs/api/*.md; MkDocs checks and rewrites it
        return f"[`docs/{path}.md{anchor}`]({url})"

    text = _ROLE.sub(role, text)
    text = _PAGE.sub(page, text)
    return _LITERAL.sub(r"\1:", text)


def _objects(obj: griffe.Object):
    yield obj
    for member in obj.members.values():
        if not member.is_alias:
            yield from _objects(member)


class RstRoles(griffe.Extension):
    def on_package(self, *, pkg: griffe.Module, **kwargs) -> None:
        for obj in _objects(pkg):
            if obj.docstring is not None:
                obj.docstring.value = _rewrite(obj, obj.docstring.value)
