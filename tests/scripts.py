"""Import a recipe, example or benchmark script (they are files, not package modules) in tests."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RECIPES = REPO / "recipes"
EXAMPLES = REPO / "examples"


def load_script(path: Path, module_name: str | None = None):
    """The module a script file defines, executed once under ``module_name`` (default: from its name)."""
    path = Path(path)
    spec = importlib.util.spec_from_file_location(module_name or f"rgmt_script_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # what dataclasses (and pickling) look a module's classes up in
    spec.loader.exec_module(module)
    return module
