"""Property tests of the host decoder (logger.decoder.decode_frames) on hostile frames.

Never raises; every frame read lands either in the decoded table or in the rejects with a kind
and a reason (a counter gap is both: reported, frame kept); under in-order loss and duplication
the counter-gap counts account for every frame that went missing or came twice. Derandomized.
"""

from __future__ import annotations

import can
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from slipsense.host import protocol
from slipsense.host.logger.decoder import decode_frames
from slipsense.host.logger.logread import LogFrame
from slipsense.host.logger.synthetic import synthetic_run
from slipsense.host.protocol.framecheck import KINDS

PROPS = settings(max_examples=150, derandomize=True, database=None, deadline=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
RUN = synthetic_run(12, seed=7)  # valid frames of every kind, as the SIL sends them
IDS = sorted({m.frame_id for m in protocol.database().messages})
TIMES = st.one_of(st.floats(0, 2e9), st.floats(allow_nan=True, allow_infinity=True))


@st.composite
def hostile_frame(draw) -> can.Message:
    """Random frames, DBC identifiers with random payloads, and valid frames with bit flips."""
    kind = draw(st.sampled_from(["random", "dbc_id", "mutated", "valid", "error", "remote"]))
    t = draw(TIMES)
    if kind == "error":
        return can.Message(timestamp=t, is_error_frame=True)
    if kind in ("valid", "mutated"):
        m = draw(st.sampled_from(RUN))
        data = bytearray(m.data)
        if kind == "mutated" and data:
            for _ in range(draw(st.integers(1, 3))):
                data[draw(st.integers(0, len(data) - 1))] ^= 1 << draw(st.integers(0, 7))
        return can.Message(timestamp=t, arbitration_id=m.arbitration_id, data=bytes(data),
                           is_extended_id=False)
    ext = kind == "random" and draw(st.booleans())
    fid = draw(st.integers(0, 0x1FFFFFFF if ext else 0x7FF)) if kind == "random" else \
        draw(st.sampled_from(IDS))
    data = draw(st.binary(max_size=8))
    return can.Message(timestamp=t, arbitration_id=fid, data=data, is_extended_id=ext,
                       is_remote_frame=kind == "remote", dlc=len(data))


@PROPS
@given(st.lists(hostile_frame(), max_size=40))
def test_every_frame_is_decoded_or_rejected_with_a_reason(msgs):
    result = decode_frames(LogFrame(m, f"#{i}") for i, m in enumerate(msgs))
    assert result.frames_read == len(msgs)
    by_where: dict[str, list[str]] = {}
    for r in result.rejects:
        assert r["kind"] in KINDS and str(r["reason"]).strip()
        by_where.setdefault(str(r["where"]), []).append(str(r["kind"]))
    rejected = [w for w, kinds in by_where.items() if "counter_gap" not in kinds]
    # Each frame is exactly one of: decoded (maybe with one counter-gap report) or rejected
    # (one reason, or one per out-of-range signal).
    assert len(result.rows) + len(rejected) == len(msgs)
    for kinds in by_where.values():
        assert kinds == ["counter_gap"] or "counter_gap" not in kinds
        assert len(kinds) == 1 or set(kinds) == {"out_of_range"}
    assert sum(result.counts.values()) == len(result.rejects)
    g = result.gaps
    assert result.counts["counter_gap"] == g.duplicated + g.out_of_order + \
        sum(1 for r in result.rejects if str(r["reason"]).endswith(" lost"))


def _counted_frames() -> dict[int, list[can.Message]]:
    """The run's frames that carry an alive counter, per identifier, in send order."""
    out: dict[int, list[can.Message]] = {}
    for m in RUN:
        if "Counter" in [s.name for s in protocol.message(m.arbitration_id).signals]:
            out.setdefault(m.arbitration_id, []).append(m)
    return out


COUNTED = _counted_frames()


@PROPS
@given(st.sampled_from(sorted(COUNTED)), st.data())
def test_counter_gaps_account_for_every_lost_and_duplicated_frame(fid, data):
    sent = COUNTED[fid]
    # Any loss pattern with bursts shorter than 8 (the counter is 4 bits: a step of 9..15 reads
    # as a late frame), and any frames delivered twice in a row. The first and the last frame
    # arrive: a loss after the last frame received leaves no counter step to see it by.
    keep = [True] + data.draw(st.lists(st.booleans(), min_size=len(sent) - 2,
                                       max_size=len(sent) - 2)) + [True]
    run = 0
    for i, k in enumerate(keep):
        run = 0 if k else run + 1
        if run == 8:
            keep[i] = True
            run = 0
    received = []
    dups = 0
    for m, k in zip(sent, keep, strict=True):
        if k:
            received.append(m)
            if data.draw(st.booleans()):
                received.append(m)
                dups += 1
    result = decode_frames(LogFrame(m, f"#{i}") for i, m in enumerate(received))
    assert len(result.rows) == len(received)  # counter gaps keep the frame
    assert result.gaps.lost == len(sent) - sum(keep)  # sent = received + counted lost
    assert result.gaps.duplicated == dups
    assert result.gaps.out_of_order == 0


LONG_RUN = synthetic_run(60, seed=11)  # long enough for bursts beyond a counter's 16 values


def _of(name: str) -> list[can.Message]:
    fid = protocol.message(name).frame_id
    return [m for m in LONG_RUN if m.arbitration_id == fid]


def _keep_with_bursts(data, n: int) -> list[bool]:
    """The first two frames and the last arrive; in between any bursts of losses, long ones
    (16 and more: a whole counter wrap) included."""
    keep = [True, True]
    while len(keep) < n - 1:
        if data.draw(st.booleans()):
            keep += [False] * min(data.draw(st.integers(1, 40)), n - 1 - len(keep))
        else:
            keep.append(True)
    return keep + [True]


@PROPS
@given(st.data())
def test_heartbeats_lost_behind_a_wrapped_counter_are_counted_exactly(data):
    sent = _of("NODE_STATUS")
    keep = _keep_with_bursts(data, len(sent))
    received = [m for m, k in zip(sent, keep, strict=True) if k]
    result = decode_frames(LogFrame(m, f"#{i}") for i, m in enumerate(received))
    assert result.gaps.lost == len(sent) - len(received)  # Uptime counts what Counter cannot
    assert result.gaps.out_of_order == result.gaps.duplicated == 0


@PROPS
@given(st.sampled_from(["APEX_ESTIMATE", "APEX_PREDICTION", "PHASE_TIMING"]), st.data())
def test_a_wrap_on_a_stride_frame_is_bounded_and_said(name, data):
    sent = _of(name)
    keep = _keep_with_bursts(data, len(sent))
    received = [m for m, k in zip(sent, keep, strict=True) if k]
    result = decode_frames(LogFrame(m, f"#{i}") for i, m in enumerate(received))
    g = result.gaps
    lost = len(sent) - len(received)
    assert g.out_of_order == 0  # a burst is not taken for a late frame: the Stride went ahead
    assert g.lost <= lost <= g.lost + g.may_hide
    if lost > g.lost:  # a wrap hid some: the summary says how many at most
        assert f"may hide up to {g.may_hide} more" in result.summary()
