"""A griffe extension for the docs build: rgmt's docstrings use Sphinx roles, the site is Markdown.

``:class:`~rgmt.envs.G1TrackingEnv``` becomes a link to the object's API entry when the site
documents it and plain code otherwise (an *optional* autorefs reference, so an object the site
does not document never breaks ``mkdocs build --strict``). A role's relative target is looked up
from the docstring's module. A line ending in ``::`` (a reStructuredText literal block) ends in
``:`` instead; the indented block below it renders as code in Markdown too.
"""

from __future__ import annotations

import re

import griffe

_ROLE = re.compile(r":(?:py:)?(class|func|meth|mod|data|attr|obj|exc):`(~?)([^`<>]+?)`")
_LITERAL = re.compile(r"(\S)::[ \t]*$", re.MULTILINE)


def _rewrite(text: str, module: str) -> str:
    def role(match: re.Match) -> str:
        _, tilde, target = match.groups()
        target = target.strip().rstrip("()")
        label = target.rsplit(".", 1)[-1] if tilde else target
        identifier = target if target.split(".", 1)[0] in {"rgmt", "torchrl", "tensordict", "torch", "gymnasium", "mujoco", "numpy"} else f"{module}.{target}"
        return f'<autoref identifier="{identifier}" optional><code>{label}</code></autoref>'

    text = _ROLE.sub(role, text)
    return _LITERAL.sub(r"\1:", text)


class RstRoles(griffe.Extension):
    def on_instance(self, *, node, obj: griffe.Object, agent, **kwargs) -> None:  # griffe >= 1.0
        if obj.docstring is not None:
            obj.docstring.value = _rewrite(obj.docstring.value, obj.module.path)
