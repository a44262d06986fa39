"""The package layers: rendering (rgmt.viz) sits above the env (rgmt.envs), never below it."""

import subprocess
import sys


def _modules_after(statement: str) -> set[str]:
    code = f"import sys\n{statement}\nprint('\\n'.join(m for m in sys.modules if m.startswith('rgmt')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300)
    return set(out.stdout.split())


def test_importing_rgmt_envs_does_not_import_rgmt_viz():
    loaded = _modules_after("import rgmt.envs")
    assert "rgmt.envs" in loaded
    assert not any(m == "rgmt.viz" or m.startswith("rgmt.viz.") for m in loaded), sorted(loaded)


def test_rgmt_viz_render_imports_on_its_own():
    loaded = _modules_after("import rgmt.viz.render")
    assert "rgmt.viz.render" in loaded
