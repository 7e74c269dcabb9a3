"""Documentation checks: every public module, class and function has a docstring, and the
README's Quick start has exactly the two one-line commands."""

import importlib
import inspect
import pkgutil
import re
from pathlib import Path

import adaptarm

SKIP_MODULES = {"adaptarm.__main__"}


def _modules():
    for info in pkgutil.walk_packages(adaptarm.__path__, "adaptarm."):
        if info.name in SKIP_MODULES:
            continue
        yield importlib.import_module(info.name)


def test_public_objects_have_docstrings():
    missing = []
    for mod in _modules():
        if not (mod.__doc__ or "").strip():
            missing.append(mod.__name__)
        for name, obj in vars(mod).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
                continue
            if inspect.isclass(obj) or inspect.isfunction(obj):
                if not (obj.__doc__ or "").strip():
                    missing.append(f"{mod.__name__}.{name}")
                if inspect.isclass(obj):
                    for mname, meth in vars(obj).items():
                        if mname.startswith("_") or not inspect.isfunction(meth):
                            continue
                        if not inspect.getdoc(getattr(obj, mname)):
                            missing.append(f"{mod.__name__}.{name}.{mname}")
    assert not missing, f"missing docstrings: {missing}"


def test_readme_quick_start_has_two_one_line_commands():
    text = (Path(__file__).parents[1] / "README.md").read_text()
    section = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```(?:sh|bash)?\n(.*?)```", section, re.S).group(1)
    lines = [ln for ln in block.splitlines() if ln.strip()]
    assert len(lines) == 2
    assert "adaptarm paper" in lines[0] and "pip install" in lines[0]
    assert "pytest" in lines[1] and "pip install" in lines[1]
    ci = (Path(__file__).parents[1] / ".ci" / "run").read_text()
    assert lines[1].strip() in ci
