"""The core built for the host and for the STM32F405 (run under QEMU netduinoplus2) gives the
same bits on golden vectors: the MLP (the ARM build uses the SMLAD kernel, the host the portable
C one) on >= 1000 input vectors, random and edge cases incl. saturating ones, and the contact
timing state machine on edge streams with bounces, missing edges, stuck gaps and timer wraps."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from slipsense import qemu
from slipsense.host import protocol

I32_MIN, I32_MAX = -(2**31), 2**31 - 1
NOMINAL = [300_000, 250_000, 19_000, 10_000, 250_000, 19_000, 10_000]


def mlp_vectors(rng: np.random.Generator) -> np.ndarray:
    lo = np.array([50_000, 50_000, 12_000, 5_000, 50_000, 12_000, 5_000])
    hi = np.array([800_000, 500_000, 28_000, 10_000, 500_000, 28_000, 10_000])
    realistic = rng.integers(lo, hi, size=(600, 7), endpoint=True)
    full = rng.integers(I32_MIN, I32_MAX, size=(400, 7), endpoint=True)
    # one input at a time at the int32 extremes and around 0, the others nominal
    edges = []
    for k in range(7):
        for v in (I32_MIN, I32_MIN + 1, -1, 0, 1, I32_MAX - 1, I32_MAX):
            row = list(NOMINAL)
            row[k] = v
            edges.append(row)
    corners = [[I32_MIN] * 7, [I32_MAX] * 7, [0] * 7, [I32_MAX, I32_MIN] * 3 + [I32_MAX]]
    # far outside the trained region but not at the int32 limits: saturates inside the network
    saturating = rng.integers(10**8, 10**9, size=(100, 7)) * rng.choice([-1, 1], size=(100, 7))
    return np.vstack([realistic, full, np.array(edges), np.array(corners), saturating])


def contact_records(rng: np.random.Generator) -> list[str]:
    recs = ["C 5000 2000000",
            # a clean stride first, hand-computed below: T_f = 300000, T_s = 250000
            "E 1000 1", "E 300000 0", "E 600000 1", "E 850000 0"]
    t = 850_000
    for start in (1_000_000, 2**32 - 1_500_000):   # the second stream wraps the 32-bit timer
        t = start
        closed = 1
        for _ in range(300):
            r = rng.random()
            if r < 0.08:
                gap = int(rng.integers(100, 4_999))          # a bounce inside the debounce
            elif r < 0.12:
                closed ^= 1                                  # a missing edge: same kind twice
                gap = int(rng.integers(100_000, 400_000))
            elif r < 0.14:
                gap = int(rng.integers(2_000_001, 3_000_000))  # stuck longer than the timeout
                recs.append(f"P {(t + gap - 1000) % 2**32}")
            else:
                gap = int(rng.integers(100_000, 600_000))
            t = (t + gap) % 2**32
            recs.append(f"E {t} {closed}")
            closed ^= 1
            if rng.random() < 0.1:
                recs.append(f"P {(t + int(rng.integers(0, 3_000_000))) % 2**32}")
        recs.append("C 3000 1000000")
    # a clean stride across the 32-bit wrap, hand-computed below: T_f = 300000, T_s = 250000
    w = 2**32
    recs += ["C 5000 2000000", f"E {w - 700_000} 1", f"E {w - 400_000} 0", f"E {w - 100_000} 1",
             "E 150000 0"]
    return recs


def frame_record(frame_id: int, data: bytes) -> str:
    return f"R {frame_id} {len(data)} " + " ".join(str(b) for b in data)


def app_records(rng: np.random.Generator) -> list[str]:
    """The whole application: strides with a leg command before each touchdown, heartbeats,
    and bad frames (wrong check value, wrong length, stale counter, unknown id)."""
    leg_id = protocol.message("LEG_COMMAND").frame_id
    recs = ["S 42", "T 0"]
    t, counter = 10_000, 0
    for i in range(40):
        counter += 1
        phi, leg = float(rng.uniform(1.75, 2.05)), float(rng.uniform(0.85, 1.0))
        data = protocol.encode("LEG_COMMAND", {"PhiTd": phi, "LegLengthTd": leg,
                                               "Stride": i % 256, "BootId": 42}, counter=counter)
        recs.append(frame_record(leg_id, data))
        if i % 10 == 3:
            recs.append(frame_record(leg_id, data[:7]))                       # wrong length
            recs.append(frame_record(leg_id, data[:7] + bytes([data[7] ^ 0x5A])))  # bad check
            recs.append(frame_record(leg_id, data))                           # stale counter
            recs.append(frame_record(0x123, data))                            # unknown id
        t_stance = int(rng.integers(150_000, 300_000))
        t_flight = int(rng.integers(250_000, 450_000))
        recs += [f"X {t} 1", f"T {t + 1000}"]
        t += t_stance
        recs += [f"X {t} 0", f"T {t + 500}"]
        for k in range(1, t_flight // 100_000 + 1):   # heartbeats in flight
            recs.append(f"T {t + 100_000 * k}")
        t += t_flight
    return recs


@pytest.fixture(scope="module")
def golden_records() -> str:
    rng = np.random.default_rng(20261214)
    lines = ["# slipsense golden vectors", "I"]
    lines += ["M " + " ".join(str(int(v)) for v in row) for row in mlp_vectors(rng)]
    lines += contact_records(rng)
    lines += app_records(rng)
    return "\n".join(lines) + "\n"


def test_host_and_arm_agree_bit_for_bit(golden_records: str) -> None:
    host = qemu.run_golden_host(golden_records).splitlines()
    arm = qemu.run_golden_arm(golden_records).splitlines()
    n_records = sum(1 for ln in golden_records.splitlines() if ln and not ln.startswith("#"))
    assert host[-1] == f"END records {n_records}"
    assert len(arm) == len(host), (len(arm), len(host))
    diff = [(i, h, a) for i, (h, a) in enumerate(zip(host, arm, strict=True)) if h != a]
    assert not diff, f"{len(diff)} lines differ, first: {diff[:3]}"

    mlp = [ln.split() for ln in host if ln.startswith("M ")]
    assert len(mlp) >= 1000
    assert all(len(f) == 6 for f in mlp), "every vector gives 4 outputs and a status"
    outs = np.array([[int(x) for x in f[1:]] for f in mlp])
    assert len({tuple(r) for r in outs[:, :4]}) > 500, "outputs barely vary: a degenerate run"
    assert np.any(outs[:, 4] & 32), "no vector saturated: the edge cases did not reach the clamp"
    assert np.any(outs[:, 4] & 1), "no vector was flagged outside the trained region"
    assert outs[:, 0].min() >= -32768 and outs[:, 0].max() <= 32767      # Xdot raw range
    assert outs[:, 1].min() >= 0 and outs[:, 1].max() <= 65535            # Y raw range

    # the hand-computed first stride: edges 1000 (td), 300000 (lo), 600000 (td), 850000 (lo)
    strides = [ln.split() for ln in host if ln.startswith("E 3 ")]
    assert strides[0][2:7] == ["300000", "250000", "600000", "850000", "1"]
    assert strides[-1][2:7] == ["300000", "250000", str(2**32 - 100_000), "150000", "1"]
    assert int(strides[-1][7]) & 8, "the stride across the wrap is not flagged as wrapped"
    flags = {int(s[7]) for s in strides}
    assert any(f & 1 for f in flags) and any(f & 2 for f in flags), flags
    polls = [ln.split() for ln in host if ln.startswith("P ")]
    assert any(p[1] == "1" for p in polls), "the stuck-switch timeout never fired"

    # the application's frames: each decodes through the DBC and carries a valid check value
    frames = [[int(x) for x in ln.split()[1:]] for ln in host if ln.startswith("F ")]
    names = []
    for fid, n, *data in frames:
        assert n == len(data)
        assert protocol.check_ok(fid, bytes(data)), f"bad check value in frame {fid:#x}"
        names.append(protocol.message(fid).name)
        protocol.message(fid).decode(bytes(data))
    assert names.count("APEX_ESTIMATE") >= 30 and names.count("APEX_PREDICTION") >= 30
    assert names.count("PHASE_TIMING") >= 38 and names.count("NODE_STATUS") >= 40
    rx = [ln.split()[1] for ln in host if ln.startswith("R ")]
    # 40 accepted; per bad group: length and check rejected, stale rejected, unknown id
    assert rx.count("0") == 40 and rx.count("1") == 12 and rx.count("3") == 4, rx


@pytest.mark.parametrize(("records", "message"), [
    ("M 1 2 x 4 5 6 7\n", "ERROR line 1: r2: not an integer"),
    ("# c\nM 1 2 3\n", "ERROR line 2: r3: missing"),
    ("M 1 2 3 4 5 6 2147483648\n", "ERROR line 1: r6: out of range"),
    ("E 5 2\n", "ERROR line 1: closed: out of range"),
    ("Z 1\n", "ERROR line 1: record: unknown kind (want M, B, N, C, E, P, I, S, X, T, R or K)"),
    ("T 5\n", "ERROR line 1: record: application record before S"),
    ("S 1\nR 256 2 1 300\n", "ERROR line 2: b1: out of range"),
])
def test_bad_records_name_line_and_field_on_both(records: str, message: str) -> None:
    with pytest.raises(RuntimeError, match="failed"):
        qemu.run_golden_host(records)
    with pytest.raises(RuntimeError, match="failed"):
        qemu.run_golden_arm(records)
    res = subprocess.run([str(qemu.GOLDEN_HOST)], input=records, capture_output=True,
                         text=True, check=False)
    assert res.returncode == 1
    assert res.stdout.splitlines()[-1] == message
