"""The bus spec is parsed twice, by the node (firmware/port/posix/bus.c) and by the Python tools
(host.protocol.bus.parse_bus_spec): both take and refuse the same specs, and name a taken one
the same way, so a spec that works for `slipsense log` works for the node and back."""

from __future__ import annotations

import random
import subprocess

import pytest

from slipsense.hil_sim.sil.node import NodeProcess, NodeStartError
from slipsense.host.protocol.bus import parse_bus_spec

PORT = random.randint(20000, 60000)
TAKEN = [
    f"udp_multicast:239.74.163.2:{PORT}",
    f"udp_multicast:[ff15:7079:7468:6f6e:6465:6d6f:6d63:6173]:{PORT + 1}",
    f"udp_multicast:[FF15:7079:7468:6F6E:6465:6D6F:6D63:6173]:{PORT + 2}",
    f"udp_multicast:[ff15::1:2]:{PORT + 3}",
]
REFUSED = [
    "pcan:1",
    "udp_multicast:10.0.0.1",
    "udp_multicast:239.1.1.1:0",
    "udp_multicast:239.1.1.1:70000",
    "udp_multicast:239.1.1.1:12ab",
    "udp_multicast:notanip",
    "udp_multicast:[ff15::1",
    "udp_multicast:[ff15::1]x",
    "udp_multicast:2001:db8::1",
    "socketcan:",
]


@pytest.mark.needs_host_build
@pytest.mark.parametrize("spec", TAKEN)
def test_a_spec_both_take_is_named_the_same(node_binary, spec):
    name = str(parse_bus_spec(spec))
    with NodeProcess(spec, lockstep=True, binary=node_binary) as node:
        ready = node.ready_line
    assert ready.startswith(f"slipsense_node: ready on {name}, "), (ready, name)


@pytest.mark.needs_host_build
@pytest.mark.parametrize("spec", REFUSED)
def test_a_spec_one_refuses_the_other_refuses(node_binary, spec):
    with pytest.raises(ValueError, match="bad bus spec"):
        parse_bus_spec(spec)
    r = subprocess.run([str(node_binary), "--bus", spec, "--lockstep"], capture_output=True,
                       text=True, timeout=10)
    assert r.returncode == 2, (spec, r.stdout, r.stderr)
    assert "ready" not in r.stdout


def test_the_node_process_wrapper_reports_a_refused_spec(node_binary):
    with pytest.raises(NodeStartError, match="exited at start"):
        NodeProcess("pcan:1", lockstep=True, binary=node_binary).start()
