"""Shared fixtures and markers. The tests run from a source checkout: `make test` builds the host
firmware (build/host) and the STM32F405 image (build/firmware) before pytest starts."""

from __future__ import annotations

from pathlib import Path

import pytest

from slipsense import binaries


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "slow: long-running test (still run by make test and CI)")
    config.addinivalue_line(
        "markers", "needs_host_build: needs build/host (`make firmware-host`, run by `make test`)")
    config.addinivalue_line(
        "markers", "needs_firmware: needs build/firmware (`make firmware`, run by `make test`)")


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The source checkout."""
    return binaries.source_root()


def _built(path: Path, make_target: str) -> Path:
    if not path.exists():
        pytest.fail(f"{path} is missing: run `make {make_target}`", pytrace=False)
    return path


@pytest.fixture(scope="session")
def node_binary() -> Path:
    """The SIL node, built (a missing build fails the test: it is never skipped)."""
    return _built(binaries.node_binary(), "firmware-host")


@pytest.fixture(scope="session")
def ss_infer_binary() -> Path:
    """The firmware core's inference filter, built."""
    return _built(binaries.ss_infer_binary(), "firmware-host")
