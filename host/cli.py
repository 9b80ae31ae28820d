"""`slipsense`: one command, with subcommands contributed by each package.

Each package exposes ``register(subparsers)`` in its own ``cli`` module and sets ``func`` on the
parsers it adds. Those modules import heavy dependencies (torch, scipy) inside the handlers, so
``slipsense --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import re
import signal
import sys
import threading

from slipsense import __version__, binaries, progress
from slipsense.outputs import OutputError

# Modules that contribute subcommands, in the order they appear in --help.
COMMAND_MODULES = (
    "slipsense.hil_sim.slip.cli",
    "slipsense.model_export.cli",
    "slipsense.model_export.buildmodel",
    "slipsense.host.logger.cli",
    "slipsense.hil_sim.sil.cli",
)


# Packages only some commands need, and how to get them.
OPTIONAL_MODULES = {
    "torch": "the estimator's networks: `make setup`, or pip install 'slipsense[train]'",
    "pyarrow": "writing .parquet: pip install pyarrow",
}


class CliError(Exception):
    """A user-facing error: printed as one line, exit status 2, no traceback."""


def version_text() -> str:
    """The package version, the checkout's `git describe` and the committed default's model id."""
    from slipsense.model_export.estimator.card import code_version

    model_id = "unknown"
    root = binaries.checkout_root()
    header = root / "firmware" / "models" / "model_default.h" if root else None
    if header is not None and header.is_file():
        m = re.search(r"#define SS_MODEL_DEFAULT_ID (0x[0-9A-Fa-f]+)u", header.read_text())
        model_id = m.group(1) if m else model_id
    return f"slipsense {__version__} (git {code_version()}, default model id {model_id})"


class _VersionAction(argparse.Action):
    """--version, computed only when asked (it runs git and reads the model header)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        print(version_text())
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="slipsense",
        description=(
            "Apex-state estimation for SLIP runners from a foot contact switch: the SLIP model, "
            "the estimator, the firmware exporter, the SIL bench and the CAN tools. All physics "
            "quantities are non-dimensional (lengths / L, time * sqrt(g/L)) unless an option "
            "says otherwise."
        ),
    )
    parser.add_argument("--version", action=_VersionAction, nargs=0,
                        help="show the version, the checkout's git describe and the default "
                        "model id, and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # that part of the tool is not built yet
                continue
            raise
        module.register(sub)
    for command in sub.choices.values():  # one rule: every command takes --quiet
        if "--quiet" not in command._option_string_actions:
            command.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def one_line(text: str) -> str:
    """A message as one printable line: control characters (a file name or card field may hold
    any) are written as escapes, so an error stays one line on every terminal."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode() for c in text)


def _stop_on_signal(signum: int, _frame: object) -> None:
    """SIGTERM and SIGHUP end a command like Ctrl-C: context managers close files and stop the
    processes they started (the SIL node, the recorder) instead of leaving them behind."""
    raise KeyboardInterrupt(signal.Signals(signum).name)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    progress.set_quiet(args.quiet)
    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous = {sig: signal.signal(sig, _stop_on_signal)
                    for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        return int(args.func(args) or 0)
    except (CliError, OutputError) as exc:
        print(f"slipsense {args.command}: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        if exc.name not in OPTIONAL_MODULES:
            raise
        print(f"slipsense {args.command}: error: needs {exc.name} ({OPTIONAL_MODULES[exc.name]}),"
              " which is not installed", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"slipsense {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    sys.exit(main())
