"""Documentation checks: every public module, class and function has a docstring that passes
numpydoc's validation, and the README's Quick start has exactly the two one-line commands."""

import importlib
import inspect
import pkgutil
import re
from pathlib import Path

import pytest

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


#: numpydoc checks every public docstring must pass: the sections parse and come in the standard
#: order (GL06 unknown section, GL07 wrong order), documented parameters exist in the signature
#: and follow its order (PR02, PR03), "name : type" is written with its spaces (PR10), and the
#: summary is a sentence (SS03). Sections that the house style leaves out (Returns of a named
#: value, See Also, Examples) are not required.
NUMPYDOC_CHECKS = ("GL06", "GL07", "PR02", "PR03", "PR10", "SS03")


def _public_objects():
    """Dotted names of every public class, function, method and property of the package."""
    names = []
    for mod in _modules():
        for name, obj in vars(mod).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
                continue
            if not (inspect.isclass(obj) or inspect.isfunction(obj)):
                continue
            names.append(f"{mod.__name__}.{obj.__qualname__}")
            if inspect.isclass(obj):
                names += [f"{mod.__name__}.{obj.__qualname__}.{m}" for m, v in vars(obj).items()
                          if not m.startswith("_") and (inspect.isfunction(v) or isinstance(v, property))]
    return sorted(set(names))


def numpydoc_problems(names, checks=NUMPYDOC_CHECKS) -> list[str]:
    """``name: CODE message`` for each of ``checks`` that numpydoc's validation flags (and for
    a docstring numpydoc cannot parse at all)."""
    from numpydoc.validate import validate

    problems = []
    for name in names:
        try:
            report = validate(name)
        except Exception as exc:  # numpydoc raises on a docstring it cannot parse
            problems.append(f"{name}: does not parse ({type(exc).__name__}: {exc})")
            continue
        problems += [f"{name}: {code} {msg}" for code, msg in report["errors"] if code in checks]
    return problems


def test_public_docstrings_pass_numpydoc_validation():
    names = _public_objects()
    assert len(names) > 200 and "adaptarm.scenario.load_scenario" in names
    problems = numpydoc_problems(names)
    assert not problems, "\n".join(problems)


@pytest.mark.filterwarnings("ignore:Unknown section Remarks")
def test_numpydoc_validation_flags_what_it_should():
    """The check itself: a parameter documented but not in the signature, an unknown section
    and a parameter line without its spaces are each flagged."""
    import types

    mod = types.ModuleType("adaptarm_docs_probe")

    def wrong(q, qd):
        """Do nothing.

        Parameters
        ----------
        q : ndarray
            Joint positions.
        qdd : ndarray
            Not a parameter of this function.
        qd: ndarray
            Written without the space.

        Remarks
        -------
        Not a numpydoc section.
        """

    wrong.__module__ = mod.__name__
    wrong.__qualname__ = "wrong"
    mod.wrong = wrong
    import sys

    sys.modules[mod.__name__] = mod
    try:
        codes = {p.split()[1] for p in numpydoc_problems(["adaptarm_docs_probe.wrong"])}
    finally:
        del sys.modules[mod.__name__]
    assert {"PR02", "PR10", "GL06"} <= codes, codes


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
