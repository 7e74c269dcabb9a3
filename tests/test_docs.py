"""Documentation checks: every public module, class and function has a docstring that passes
numpydoc's validation, the README's Quick start has exactly the two one-line commands, and the
documentation site's generated references agree with the code.

The reference generators (``docs/_ext/scenario_keys.py``, ``docs/_ext/cli_reference.py``) are
plain Python and are checked here without the docs tools: every key the scenario schema accepts
is in the key reference with its unit, its defaults are what validation fills in, and every
command-line option is in the command reference. The whole build (Sphinx, warnings as errors)
is a slow test, skipped where Sphinx is not installed; ``.ci/docs`` builds it in CI.
"""

import ast
import contextlib
import copy
import importlib
import importlib.util
import inspect
import pkgutil
import re
import subprocess
import sys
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
                names += [
                    f"{mod.__name__}.{obj.__qualname__}.{m}"
                    for m, v in vars(obj).items()
                    if not m.startswith("_") and (inspect.isfunction(v) or isinstance(v, property))
                ]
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


# ------------------------------------------------------------------ the documentation site
ROOT = Path(__file__).resolve().parents[1]
EXT = ROOT / "docs" / "_ext"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, EXT / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(name, mod)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def keys_mod():
    return _load("scenario_keys")


@pytest.fixture(scope="module")
def keys(keys_mod):
    return keys_mod.collect()


def _leaves(data: dict, tables: set[str], prefix: str = "") -> set[str]:
    """Dotted paths of a normalised scenario, descending into the tables of the reference."""
    out = set()
    for k, v in data.items():
        path = f"{prefix}{k}"
        out.add(path)
        if isinstance(v, dict) and path in tables:
            out |= _leaves(v, tables, path + ".")
    return out


def _schema_literals() -> set[str]:
    """Key names written in the schema's source: the first argument of each ``take``,
    ``raw`` and ``has`` call, and the names of each ``only`` call and of each loop over a
    tuple of names."""
    import adaptarm.scenario.schema as schema

    tree = ast.parse(Path(schema.__file__).read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.args:
            arg = node.args[0]
            if node.func.attr in ("take", "raw", "has") and isinstance(arg, ast.Constant):
                names.add(arg.value)
            if node.func.attr == "only" and isinstance(arg, (ast.Tuple, ast.List)):
                names |= {e.value for e in arg.elts if isinstance(e, ast.Constant)}
        if isinstance(node, ast.For) and isinstance(node.iter, ast.Tuple):
            for e in node.iter.elts:
                if isinstance(e, ast.Constant) and isinstance(e.value, str):
                    names.add(e.value)
                if isinstance(e, ast.Tuple) and isinstance(e.elts[0], ast.Constant):
                    names.add(e.elts[0].value)
    return names


def test_reference_lists_every_key_of_the_examples(keys):
    """Every key that load_scenario fills in for the shipped scenarios is in the reference."""
    from adaptarm.errors import AdaptarmError
    from adaptarm.scenario import load_scenario

    paths = {k.path for k in keys}
    tables = {k.path for k in keys if k.table}
    files = sorted((ROOT / "examples").glob("*.toml"))
    files += sorted((ROOT / "src" / "adaptarm" / "scenarios").glob("*.toml"))
    checked = 0
    for f in files:
        try:
            scn = load_scenario(f)
        except AdaptarmError as exc:
            if "extra" in str(exc):  # a URDF robot without the urdf extra
                continue
            raise
        checked += 1
        missing = sorted(
            set().union(*(_leaves(sec, tables, f"{name}.") for name, sec in scn.data.items()))
            - paths
        )
        assert not missing, f"{f.name}: keys not in the reference: {missing}"
    assert checked >= 3


def test_reference_lists_every_key_named_in_the_schema(keys):
    from adaptarm.control.catalogue import LAW_KEYS

    names = {k.path.rsplit(".", 1)[1] for k in keys}
    literal = _schema_literals()
    assert len(literal) > 50  # the parse found the schema's keys
    assert not sorted(literal - names), "schema keys missing from the reference"
    law_keys = {k.path for k in keys if k.path.startswith("controller.")}
    assert not sorted(f"controller.{k}" for k in LAW_KEYS if f"controller.{k}" not in law_keys)


def test_every_key_in_the_reference_is_accepted(keys, keys_mod):
    """No key in the reference is one the schema refuses as unknown: each is set, with the
    choices the reference says it needs, and validation does not call it unknown."""
    from adaptarm.errors import AdaptarmError
    from adaptarm.scenario import build_model, validate

    model = build_model({"model": keys_mod.PROBE_ROBOT})
    dims = {"n": model.dof, "p": model.n_parameters}
    by_path = {}
    for s_path, seen in keys_mod._search(keys_mod.PROBE_ROBOT)[0].items():
        by_path[s_path] = seen
    for k in keys:
        if k.path.startswith("robot."):
            continue  # a URDF robot needs the urdf extra; its keys are read before the model
        context = min(by_path[k.path].contexts, key=len)
        rec, assign = keys_mod._probe({**context}, dims)
        data: dict = {"robot": {"model": keys_mod.PROBE_ROBOT}}
        for p, v in assign.items():
            keys_mod._set(data, p, copy.deepcopy(v))
        try:
            validate(data)
        except AdaptarmError as exc:
            assert "unknown key" not in str(exc), (k.path, str(exc))
        assert k.path in {p for p, _, _ in rec.takes}, k.path


def test_defaults_are_what_validation_fills_in(keys, keys_mod):
    from adaptarm.scenario import validate

    data = validate(
        {
            "robot": {"model": "two-link-paper"},
            "controller": {"K": [1.0, 1.0]},
            "trajectory": {"qf": [1.0, 1.0], "tf": 1.0},
        }
    ).data
    dims = {"n": 2, "p": 8}
    checked = 0
    for k in keys:
        section, *rest = k.path.split(".")
        if len(rest) != 1 or rest[0] not in data[section] or k.default == "required":
            continue
        if k.path in ("controller.K", "trajectory.qf", "trajectory.tf"):
            continue
        value = data[section][rest[0]]
        want = "unset" if value is None else keys_mod._toml(value, dims)
        assert k.default.split(";")[0].split(" on ")[0] == want, k.path
        checked += 1
    assert checked > 30


def test_every_key_has_a_unit_and_no_unit_is_stale(keys, keys_mod):
    assert keys_mod.missing_units(keys) == []
    assert keys_mod.stale_units(keys) == []
    text = keys_mod.reference_rst(keys)
    for k in keys:
        assert f"``{k.path.split('.', 1)[1]}``" in text


def test_where_a_key_applies_is_said(keys):
    where = {k.path: k.where for k in keys}
    assert where["simulation.rtol"] == 'with mode = "continuous"'
    assert where["simulation.rate_hz"] == 'with mode = "sampled"'
    assert "pd-gravity" in where["controller.Kp"] and "adaptive" not in where["controller.Kp"]
    assert where["simulation.duration"] == "always"
    assert where["trajectory.qf"] == 'with kind = "cubic"'


def test_cli_reference_lists_every_command_and_option():
    import argparse

    cli = _load("cli_reference")
    text = cli.reference_rst()
    commands = cli.commands()
    assert set(commands) >= {"paper", "run", "robots", "sweep", "compare", "animate"}
    for name, parser in commands.items():
        assert f"``adaptarm {name}``" in text
        for action in parser._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            for opt in action.option_strings:
                assert opt in text, (name, opt)


@pytest.mark.slow
def test_docs_build_with_warnings_as_errors(tmp_path):
    """The site builds with -W (the command the README gives), offline."""
    for tool in ("sphinx", "numpydoc", "sphinx-mathjax-offline"):
        if importlib.util.find_spec(tool) is None:
            pytest.skip(f'{tool} is not installed (the docs extra: pip install ".[docs]")')
    out = tmp_path / "html"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "sphinx",
            "-W",
            "--keep-going",
            "-q",
            "-b",
            "html",
            "-d",
            str(tmp_path / "doctrees"),
            str(ROOT / "docs"),
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    for page in ("index.html", "theory.html", "reference/scenario.html"):
        assert (out / page).stat().st_size > 1000
    assert (out / "_static" / "mathjax" / "tex-chtml.js").exists()
    html = (out / "reference" / "scenario.html").read_text()
    assert "excitation_threshold" in html and "max_wall_s" in html


def _python_blocks() -> list[tuple[str, str]]:
    """(page, code) of every ``code-block:: python`` in the docs."""
    out = []
    for page in sorted((ROOT / "docs").rglob("*.rst")):
        lines = page.read_text().splitlines()
        for i, line in enumerate(lines):
            if line.strip() != ".. code-block:: python":
                continue
            body = []
            for ln in lines[i + 1 :]:
                if ln and not ln.startswith(" "):
                    break
                body.append(ln[3:])
            out.append((page.relative_to(ROOT).as_posix(), "\n".join(body).strip() + "\n"))
    return out


def _shell_blocks() -> list[tuple[str, str]]:
    """(page, command) of every line of every ``code-block:: sh`` in the docs."""
    out = []
    for page in sorted((ROOT / "docs").rglob("*.rst")):
        lines = page.read_text().splitlines()
        for i, line in enumerate(lines):
            if line.strip() != ".. code-block:: sh":
                continue
            for body in lines[i + 1 :]:
                if body and not body.startswith(" "):
                    break
                if body.strip() and not body.strip().startswith("#"):
                    out.append((page.relative_to(ROOT).as_posix(), body.strip()))
    return out


def test_tutorial_commands_parse_and_name_existing_files():
    """Every ``adaptarm`` command the docs give parses with the real parser, and every file of
    the repository a command or page names exists."""
    import shlex

    from adaptarm.cli import build_parser

    commands = _shell_blocks()
    assert len(commands) > 20
    parser = build_parser()
    seen = 0
    for page, line in commands:
        for part in line.split("&&"):
            words = shlex.split(part.split(" #")[0].strip().rstrip("&").strip())
            while words and "=" in words[0] and not words[0].startswith("-"):
                words = words[1:]  # VAR=value before the command
            if words[:1] == ["adaptarm"]:
                try:
                    parser.parse_args(words[1:])
                except SystemExit:
                    pytest.fail(f"{page}: the parser refuses {part.strip()!r}")
                seen += 1
    assert seen >= 15
    named = set()
    for page in (ROOT / "docs").rglob("*.rst"):
        named |= set(
            re.findall(
                r"(?:examples|docs/tutorials/files|benchmarks)/[\w./-]+"
                r"\.(?:toml|py)",
                page.read_text(),
            )
        )
    named |= set(
        re.findall(
            r"\.\./\.\./(examples/[\w./-]+)",
            "\n".join(p.read_text() for p in (ROOT / "docs").rglob("*.rst")),
        )
    )
    missing = sorted(n for n in named if "<" not in n and not (ROOT / n).exists())
    assert len(named) > 10 and not missing, missing


def test_tutorial_files_are_valid(tmp_path):
    """The sweep, the suite and the URDF scenario the tutorials run validate as they are."""
    import shutil

    from adaptarm.compare import load_suite
    from adaptarm.errors import AdaptarmError
    from adaptarm.scenario import load_scenario
    from adaptarm.sweep import load_sweep

    files = ROOT / "docs" / "tutorials" / "files"
    assert load_sweep(files / "sweep-small.toml").runs == 40
    load_suite(files / "suite-small.toml")
    try:
        from adaptarm.models.robots import urdf_path

        ur5 = urdf_path("ur5")
    except AdaptarmError as exc:
        pytest.skip(f"the URDF scenario needs the urdf extra ({exc})")
    shutil.copy(ur5, tmp_path / "robot.urdf")
    shutil.copy(files / "my-robot.toml", tmp_path / "scenario.toml")
    scn = load_scenario(tmp_path / "scenario.toml")
    assert scn.dof == 6 and scn["plant"]["payload"]["mass"] == 2.0


#: shell lines of the docs that the tutorial run leaves out: installs, the test suite itself,
#: and the line that stops the background Dask processes (the test stops them by their ids)
_NOT_RUN = ("pip install", "pytest", "kill ")


@pytest.mark.slow
def test_tutorial_commands_run(tmp_path):
    """Every shell command of the docs runs as written, from a folder that has the
    repository's ``examples`` and ``docs`` (outputs land there): the tutorials' runs, sweeps
    (locally and on a Dask scheduler and worker started as the docs say) and comparisons; then
    every Python example of the docs, in the same folder."""
    import os
    import shutil
    import signal
    import time

    for extra, module in (("urdf", "pinocchio"), ("mujoco", "mujoco")):
        if importlib.util.find_spec(module) is None:
            pytest.skip(f'the tutorials need the {extra} extra (pip install ".[all]")')
    for name in ("examples", "docs"):
        (tmp_path / name).symlink_to(ROOT / name)
    env = dict(
        os.environ,
        PATH=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""),
        MPLBACKEND="Agg",
    )
    lines = list(
        dict.fromkeys(line for _, line in _shell_blocks() if not any(s in line for s in _NOT_RUN))
    )
    assert any("dask worker" in ln for ln in lines) and any("my-robot" in ln for ln in lines)
    background = []
    try:
        for line in lines:
            if "dask" in line and shutil.which("dask", path=env["PATH"]) is None:
                continue  # without the dask extra (checked where it is installed)
            if line.endswith("&"):
                log = open(tmp_path / f"background-{len(background)}.log", "w")
                background.append(
                    subprocess.Popen(
                        ["bash", "-c", line.rstrip("&").strip()],
                        cwd=tmp_path,
                        env=env,
                        stdout=log,
                        stderr=subprocess.STDOUT,
                        start_new_session=True,
                    )
                )
                continue
            if "--backend dask" in line:  # once the worker has registered with the scheduler
                deadline = time.monotonic() + 180
                while time.monotonic() < deadline and not any(
                    "Registered to" in p.read_text() for p in tmp_path.glob("background-*.log")
                ):
                    time.sleep(1)
            proc = subprocess.run(
                ["bash", "-c", line],
                cwd=tmp_path,
                env=env,
                capture_output=True,
                text=True,
                timeout=900,
            )
            assert proc.returncode == 0, f"{line}\n{proc.stderr[-3000:]}"
        # then the Python examples, in the same folder (they read what the commands wrote)
        blocks = _python_blocks()
        assert len(blocks) >= 5
        for page, code in blocks:
            proc = subprocess.run(
                [sys.executable, "-c", code],
                cwd=tmp_path,
                env=env,
                capture_output=True,
                text=True,
                timeout=900,
            )
            assert proc.returncode == 0, f"{page}:\n{code}\n{proc.stderr[-3000:]}"
    finally:
        for p in reversed(background):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
    outs = ["paper-out", "run-out", "sweep-out", "compare-out", "my-robot-out", "real-out"]
    if shutil.which("dask", path=env["PATH"]) is not None:
        outs.append("sweep-dask")
    for out in outs:
        assert (tmp_path / out / "report.html").is_file(), out


def test_readme_is_short_and_links_to_pages_that_exist():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) < 200
    links = re.findall(r"\]\((docs/[^)#]+)\)", text)
    assert len(links) >= 10
    missing = [link for link in links if not (ROOT / link).is_file()]
    assert not missing, missing
    for page in ("getting-started", "theory", "reference/scenario", "reference/cli", "benchmarks"):
        assert f"docs/{page}.rst" in links
    assert "python -m sphinx -W --keep-going -b html docs docs/_build/html" in text
