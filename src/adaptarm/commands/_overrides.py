"""``--set KEY=VALUE``: change one key of an input file's tables from the command line.

KEY is a TOML key (``controller.gamma``, ``controller.filter.lambda``, quoted parts where a
part holds a dot: ``vary."controller.gamma".uniform``); VALUE is a TOML value (``2.0``,
``[10, 10]``, ``{ lambda = 5 }``, ``"waypoints"``), and a bare word that is not valid TOML
(``waypoints``) is taken as a string. The changes are applied in the order given to the table
read from the file, before it is validated, so a changed table is checked exactly like a file
that says the same; a later ``--set`` of the same key wins. Tables missing on KEY's path are
created; a path through a value that is not a table is an error.

:func:`apply_settings` is the one function that parses and applies them;
:func:`load_with_settings` validates the result and makes a validation error name the
``--set`` that caused it.
"""

from __future__ import annotations

import copy
import math
import re
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from adaptarm.errors import ScenarioError

T = TypeVar("T")


def keyname(k: str) -> str:
    """:func:`adaptarm.fields.keyname` (imported on use: ``adaptarm --help`` loads no NumPy)."""
    from adaptarm.fields import keyname as _keyname

    return _keyname(k)


#: what ``--help`` says of ``--set`` (each command adds what its keys address)
HELP = (
    "change one key of the input before it is validated (VALUE is TOML: 2.0, '[10, 10]', "
    "'{ lambda = 5 }'; a bare word is a string); repeatable, a later one of the same key "
    "wins"
)

# a VALUE that starts like one of TOML's compound or quoted values is not taken as a word
_NOT_A_WORD = tuple("[{\"'")


@dataclass(frozen=True)
class Setting:
    """One ``--set``: the text as given, the key's path and the value read from VALUE."""

    text: str
    path: tuple[str, ...]
    value: Any

    @property
    def key(self) -> str:
        """The key as adaptarm's messages write it (``controller.gamma``)."""
        return ".".join(keyname(p) for p in self.path)

    def record(self) -> dict[str, Any]:
        """``{"key": ..., "value": ...}`` as written to run.json (JSON types: an infinite or
        NaN number as the text ``"inf"``, ``"-inf"``, ``"nan"``)."""
        return {"key": self.key, "value": _jsonable(self.value)}


def _jsonable(v):
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_jsonable(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)  # "inf", "-inf", "nan": JSON has no such number
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    return str(v)  # a TOML date or time (validation refuses it where a number is due)


def _key_path(key: str) -> tuple[str, ...] | None:
    """The parts of a TOML key, or None if ``key`` is not one."""
    if not key or "\n" in key or "\r" in key:
        return None
    try:
        doc = tomllib.loads(f"{key} = 0")
    except tomllib.TOMLDecodeError:
        return None
    parts: list[str] = []
    node: Any = doc
    while isinstance(node, dict):
        if len(node) != 1:
            return None
        ((k, node),) = node.items()
        parts.append(k)
    return tuple(parts) if type(node) is int and node == 0 else None


def _value(text: str, given: str):
    """VALUE as TOML, or as a string where it is a bare word that TOML does not read."""
    if not text:
        raise ScenarioError(f'--set {given}: VALUE is empty (write "" for an empty string)')
    if "\n" in text or "\r" in text:
        raise ScenarioError(f"--set {given}: VALUE must be one TOML value on one line")
    try:
        doc = tomllib.loads(f"v = {text}")
    except tomllib.TOMLDecodeError as exc:
        if text.startswith(_NOT_A_WORD):
            raise ScenarioError(
                f"--set {given}: VALUE {text!r} is not a valid TOML value ({exc})"
            ) from None
        return text  # a bare word: a string
    if list(doc) != ["v"]:
        raise ScenarioError(f"--set {given}: VALUE must be one TOML value")
    return doc["v"]


def parse_setting(text: str) -> Setting:
    """Read one ``KEY=VALUE``.

    KEY ends at the first ``=`` after which the text before it is a TOML key (so a quoted
    part may hold ``=``); spaces around KEY and VALUE are dropped.

    Raises
    ------
    ScenarioError
        One line naming the ``--set``: no ``=``, a KEY that is not a TOML key, an empty
        VALUE, or a VALUE that starts like an array, inline table or quoted string but is
        not valid TOML.
    """
    text = str(text)
    shown = " ".join(text.split())
    if "=" not in text:
        raise ScenarioError(f"--set {shown}: must be KEY=VALUE, e.g. --set controller.gamma=2.0")
    for m in re.finditer("=", text):
        path = _key_path(text[: m.start()].strip())
        if path is not None:
            return Setting(shown, path, _value(text[m.end() :].strip(), shown))
    key = text.split("=", 1)[0].strip()
    raise ScenarioError(
        f"--set {shown}: {key!r} is not a key (give a dotted name such as "
        f'controller.gamma, with "quotes" around a part that holds a dot)'
    )


def _put(table: dict, setting: Setting, path: tuple[str, ...]) -> None:
    node = table
    for i, part in enumerate(path[:-1]):
        sub = node.get(part)
        if sub is None and part not in node:
            sub = node[part] = {}
        if not isinstance(sub, dict):
            where = ".".join(keyname(p) for p in path[: i + 1])
            raise ScenarioError(
                f"--set {setting.text}: {where} is not a table (it is "
                f"{' '.join(repr(sub).split())[:60]}), so it has no key "
                f"{keyname(path[i + 1])!r}"
            )
        node = sub
    node[path[-1]] = copy.deepcopy(setting.value)


def apply_settings(
    table: Mapping[str, Any],
    texts: Sequence[str],
    *,
    route: Callable[[tuple[str, ...]], tuple[str, ...]] | None = None,
) -> tuple[dict, list[Setting]]:
    """Parse every ``--set`` text and apply them in order to a copy of ``table``.

    Parameters
    ----------
    table : mapping
        The tables read from an input file (``tomllib`` types); not changed.
    texts : sequence of str
        The ``KEY=VALUE`` texts, in the order given; a later one of the same key wins (and a
        later key inside a table set earlier changes that table).
    route : callable, optional
        Maps a key's path to the path it is put at (``adaptarm sweep`` puts a scenario key
        into the sweep's ``[set]`` table); default the path itself.

    Returns
    -------
    (dict, list of Setting)
        The changed copy and the parsed settings.

    Raises
    ------
    ScenarioError
        One line naming the ``--set`` at fault (see :func:`parse_setting`), or one whose path
        goes through a value that is not a table.
    """
    settings = [parse_setting(t) for t in texts]
    out = copy.deepcopy(dict(table))
    for s in settings:
        _put(out, s, s.path if route is None else route(s.path))
    return out, settings


def _names(message: str, setting: Setting) -> bool:
    """Whether ``message`` names the setting's key or a table on its path (two parts at
    least: ``plant.payload`` for ``plant.payload.mass``)."""
    for n in range(len(setting.path), min(2, len(setting.path)) - 1, -1):
        for quote in (keyname, lambda p: p if keyname(p) == p else f'"{p}"'):
            key = ".".join(quote(p) for p in setting.path[:n])
            if re.search(r"(?<![\w\"-])" + re.escape(key) + r"(?![\w\"-])", message):
                return True
    return False


def load_with_settings(
    load: Callable[[Callable[[dict], dict] | None], T],
    texts: Sequence[str],
    *,
    route: Callable[[tuple[str, ...]], tuple[str, ...]] | None = None,
) -> tuple[T, list[Setting]]:
    """Validate an input with its ``--set`` changes, naming the ``--set`` in an error.

    Parameters
    ----------
    load : callable
        ``load(edit)`` reads and validates the input, passing the tables it read through
        ``edit`` first when ``edit`` is not None (with no ``--set``, ``load(None)``).
    texts : sequence of str
        The ``--set`` texts.
    route : callable, optional
        As for :func:`apply_settings`.

    Returns
    -------
    (object, list of Setting)
        What ``load`` returned and the settings applied.

    Raises
    ------
    ScenarioError
        A malformed ``--set`` (:func:`apply_settings`); or the validation error of the
        changed input, followed by ``(from --set KEY=VALUE)`` where the message names a key
        set (or a table on its path), else by ``(after --set ...; the file alone is valid)``
        where the input without the changes validates.
    """
    if not texts:
        return load(None), []
    for text in texts:  # a malformed --set is refused before the input is read
        parse_setting(text)
    settings: list[Setting] = []

    def edit(table: dict) -> dict:
        out, got = apply_settings(table, texts, route=route)
        settings[:] = got
        return out

    try:
        return load(edit), settings
    except ScenarioError as exc:
        if not settings:  # reading the input failed before the changes were applied
            raise
        message = str(exc)
        named = [s for s in settings if _names(message, s)]
        if named:
            raise ScenarioError(f"{message} (from --set {named[-1].text})") from None
        try:
            load(None)
        except ScenarioError:
            raise exc from None
        given = ", ".join(f"--set {s.text}" for s in settings)
        raise ScenarioError(f"{message} (after {given}; the file alone is valid)") from None


def add_set_option(p, addresses: str) -> None:
    """Add the repeatable ``--set KEY=VALUE`` to the argparse parser ``p``; ``addresses``
    says what its keys address (appended to :data:`HELP`)."""
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        dest="set",
        help=f"{HELP}; {addresses}",
    )


__all__ = [
    "Setting",
    "parse_setting",
    "apply_settings",
    "load_with_settings",
    "add_set_option",
    "HELP",
]
