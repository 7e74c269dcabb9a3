"""The layer contract of pyproject.toml ([tool.importlinter]): imports point down only."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_imports_point_down():
    exe = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))
    if not Path(exe).exists():
        pytest.skip("import-linter is not installed")
    env = {"PYTHONPATH": str(ROOT / "src"), "PATH": str(Path(sys.executable).parent)}
    out = subprocess.run(
        [exe, "--config", str(ROOT / "pyproject.toml")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env=env,
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    assert re.search(r"Contracts: [1-9][0-9]* kept, 0 broken", out.stdout), out.stdout[-3000:]
    # the real-time controller imports nothing of the simulator (runner, batch, loops)
    assert "A controller that runs a robot never imports the simulator KEPT" in out.stdout


def _packages():
    """Every package of adaptarm (an ``__init__.py``), by module name."""
    import adaptarm

    root = Path(adaptarm.__file__).parent
    for init in sorted(root.rglob("__init__.py")):
        rel = init.parent.relative_to(root.parent)
        yield ".".join(rel.parts)


@pytest.mark.parametrize("package", list(_packages()))
def test_every_name_a_package_promises_imports(package):
    """Each name in a package's ``__all__`` resolves (a re-export of a module that does not
    exist, or a lazy map naming a missing attribute, fails here, not in a user's code)."""
    import importlib

    mod = importlib.import_module(package)
    for name in getattr(mod, "__all__", ()):
        assert getattr(mod, name, None) is not None, f"{package}.{name}"
