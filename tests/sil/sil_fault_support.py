"""What the SIL fault tests (test_faults_bus.py, test_faults_switch.py) share: the built node,
a private udp_multicast port per run, and the short default scenario they run."""

from __future__ import annotations

import dataclasses
import random

import pytest

from slipsense.hil_sim.sil.node import NODE_BINARY
from slipsense.hil_sim.sil.scenario import DEFAULT_SCENARIO, Link, Scenario, load_scenario

GROUP = "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173"  # python-can's default IPv6 group
STRIDES = 30


@pytest.fixture(scope="module", autouse=True)
def node_built() -> None:
    if not NODE_BINARY.is_file():
        pytest.fail(f"{NODE_BINARY} is missing: run `make firmware-host` first")


def spec() -> str:
    return f"udp_multicast:[{GROUP}]:{random.randint(20000, 60000)}"


def scenario() -> Scenario:
    # a lost answer costs 150 ms of wall time, not 300, with room for a busy machine; a longer
    # silence limit, so a node restart under load is not "node lost"
    return dataclasses.replace(load_scenario(DEFAULT_SCENARIO), strides=STRIDES,
                               link=Link(response_timeout_s=0.15, node_lost_s=2.0))
