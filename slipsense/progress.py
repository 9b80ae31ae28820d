"""One rule for every progress bar: drawn on stderr only when stderr is a terminal, and never
with --quiet (which every command takes)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from tqdm import tqdm

_quiet = False


def set_quiet(quiet: bool) -> None:
    """--quiet for the whole command: no bar anywhere."""
    global _quiet
    _quiet = bool(quiet)


def bar(iterable: Iterable[Any] | None = None, *, show: bool = True, **kwargs: Any) -> tqdm:
    """A tqdm bar under the rule; show=False hides it for this call (a library caller)."""
    return tqdm(iterable, disable=True if (_quiet or not show) else None, **kwargs)
