"""Reading the project's TOML settings files (robot files, SIL scenarios) with errors that name
the file and the key, and never a silent default for a misspelt key."""

from __future__ import annotations

import math
import tomllib
from dataclasses import fields
from pathlib import Path
from typing import Any


class SettingsError(ValueError):
    """A settings file that cannot be used; the message names the file and the key."""


def fail(path: Path, key: str, why: str) -> SettingsError:
    return SettingsError(f"{path}: {key}: {why}")


def number(path: Path, key: str, value: Any, *, lo: float = -math.inf, hi: float = math.inf,
           lo_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise fail(path, key, f"must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v < lo or v > hi or (lo_open and v == lo):
        lo_txt = f"> {lo:g}" if lo_open else f">= {lo:g}"
        raise fail(path, key, f"must be finite, {lo_txt} and <= {hi:g}, got {value!r}")
    return v


def integer(path: Path, key: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise fail(path, key, f"must be an integer in {lo}..{hi}, got {value!r}")
    return value


def choice(path: Path, key: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise fail(path, key, f"must be one of {', '.join(choices)}, got {value!r}")
    return value


def table(path: Path, raw: dict[str, Any], name: str, cls: type) -> dict[str, Any]:
    """The table's items, after checking that every key is a field of the dataclass cls."""
    items = raw.get(name, {})
    if not isinstance(items, dict):
        raise fail(path, name, "must be a table ([" + name + "])")
    known = {f.name for f in fields(cls)}
    for key in items:
        if key not in known:
            raise fail(path, f"{name}.{key}", f"unknown key (known: {', '.join(sorted(known))})")
    return items


def top_level(path: Path, raw: dict[str, Any], known: set[str]) -> str:
    """Check the document's top-level keys against `known`; returns its name (key `name`, else
    the file's stem)."""
    for key in raw:
        if key not in known:
            raise fail(path, key, f"unknown key (known: {', '.join(sorted(known))})")
    name = raw.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise fail(path, "name", f"must be a non-empty string, got {name!r}")
    return name


def read_toml(p: Path) -> dict[str, Any]:
    """The parsed file (TOML syntax errors keep tomllib's line and column)."""
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        line = p.read_bytes()[: exc.start].count(b"\n") + 1
        raise SettingsError(f"{p}: line {line}: not UTF-8 text") from None
    except OSError as exc:
        raise SettingsError(f"{p}: cannot read: {exc.strerror or exc}") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SettingsError(f"{p}: {exc}") from None
    except RecursionError:
        raise SettingsError(f"{p}: arrays or tables nest too deep to be a settings file") from None
    return raw
