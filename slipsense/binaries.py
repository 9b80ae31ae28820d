"""Where the built firmware programs are: one lookup for every part of the package.

Each program is looked up in this order: an explicit path (a command-line option), the
environment variable ``SLIPSENSE_BUILD_DIR`` (a host build folder, the ``build/host`` of a
checkout), then ``build/host`` of the source checkout this package runs from. An installed
package has no checkout, so it needs the option or the variable.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV_BUILD_DIR = "SLIPSENSE_BUILD_DIR"
ENV_FIRMWARE_DIR = "SLIPSENSE_FIRMWARE_DIR"


def checkout_root() -> Path | None:
    """The source checkout holding this package (it has firmware/ beside slipsense/), or None."""
    root = Path(__file__).resolve().parent.parent
    return root if (root / "firmware" / "CMakeLists.txt").is_file() else None


def host_build_dir() -> Path | None:
    """The host build folder: $SLIPSENSE_BUILD_DIR, else the checkout's build/host."""
    env = os.environ.get(ENV_BUILD_DIR)
    if env:
        return Path(env)
    root = checkout_root()
    return root / "build" / "host" if root else None


def firmware_build_dir() -> Path | None:
    """The STM32F405 build folder: $SLIPSENSE_FIRMWARE_DIR, else the checkout's build/firmware."""
    env = os.environ.get(ENV_FIRMWARE_DIR)
    if env:
        return Path(env)
    root = checkout_root()
    return root / "build" / "firmware" if root else None


def host_program(name: str, explicit: Path | str | None = None) -> Path:
    """The path of a host-built program (it may not exist: callers say what to run)."""
    if explicit is not None:
        return Path(explicit)
    build = host_build_dir()
    if build is None:
        # An installed package without a build folder: a path that names the way out.
        return Path(f"${ENV_BUILD_DIR}") / name
    return build / name


def node_binary(explicit: Path | str | None = None) -> Path:
    """The SIL firmware node (``make firmware-host``)."""
    return host_program("slipsense_node", explicit)


def ss_infer_binary(explicit: Path | str | None = None) -> Path:
    """The firmware core's inference as a CSV filter (``make firmware-host``)."""
    return host_program("ss_infer", explicit)


def model_build(card_path: Path) -> tuple[Path | None, str]:
    """Where the host programs (node, ss_infer) of a model are built, and the command that
    builds them: a model folder's in DIR/build/host (`make firmware-host MODEL=DIR`); a committed
    model's in the checkout's build (None here: the usual lookup), which links only the default."""
    from slipsense.model_export.estimator.card import MODELS_DIR

    card_path = Path(card_path)
    folder = card_path.resolve().parent
    if folder != MODELS_DIR.resolve():
        return folder / "build" / "host", f"make firmware-host MODEL={folder}"
    if card_path.stem == "default":
        return None, "make firmware-host"
    return None, (f"slipsense export --model {card_path.stem} --name my_{card_path.stem} "
                  f"--out DIR && make firmware-host MODEL=DIR, then --model DIR")


def source_root() -> Path:
    """The source checkout; RuntimeError for an installed package (the tests need a checkout)."""
    root = checkout_root()
    if root is None:
        raise RuntimeError("slipsense is installed without its source checkout (firmware/)")
    return root
