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


def _rewrite(text: str, module: str) -> str:
    def role(match: re.Match) -> str:
        _, tilde, target = match.groups()
        target = target.strip().rstrip("()")
        label = target.rsplit(".", 1)[-1] if tilde else target
        identifier = target if target.split(".", 1)[0] in {"rgmt", "torchrl", "tensordict", "torch", "gymnasium", "mujoco", "numpy"} else f"{module}.{target}"
        return f'<autoref identifier="{identifier}" optional><code>{label}</code></autoref>'

    def page(match: re.Match) -> str:
        path, anchor = match.group(1), match.group(2) or ""
        if not (_DOCS / f"{path}.md").is_file():
            return match.group(0)
        url = f"../{path}.md{anchor}"  # relative to docs/api/*.md; MkDocs checks and rewrites it
        return f"[`docs/{path}.md{anchor}`]({url})"

    text = _ROLE.sub(role, text)
    text = _PAGE.sub(page, text)
    return _LITERAL.sub(r"\1:", text)


class RstRoles(griffe.Extension):
    def on_instance(self, *, node, obj: griffe.Object, agent, **kwargs) -> None:  # griffe >= 1.0
        if obj.docstring is not None:
            obj.docstring.value = _rewrite(obj.docstring.value, obj.module.path)
