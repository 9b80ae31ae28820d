"""The DBC and the check value: the contract every participant on the bus relies on."""

from slipsense.hil_sim.sil.link import NODE_FRAMES
from slipsense.host import protocol


def test_crc8_check_string():
    # The catalogued check value of CRC-8/SAE-J1850 (reveng catalogue).
    assert protocol.crc8_sae_j1850(b"123456789") == 0x4B


def test_checked_frame_roundtrip_and_corruption_detected():
    signals = {"PhiTd": 2.0, "LegLengthTd": 0.95, "Stride": 7, "BootId": 42}
    data = protocol.encode("LEG_COMMAND", signals, counter=3)
    assert protocol.check_ok(0x100, data)
    decoded = protocol.message("LEG_COMMAND").decode(data)
    assert abs(decoded["PhiTd"] - 2.0) < 1e-4 and decoded["Counter"] == 3
    corrupted = bytes([data[0] ^ 0x01]) + data[1:]
    assert not protocol.check_ok(0x100, corrupted)


def test_every_frame_fits_classic_can():
    for msg in protocol.database().messages:
        assert msg.length <= 8 and msg.frame_id < 0x800


def test_every_frame_is_documented_and_checked_frames_carry_counter_and_crc():
    for msg in protocol.database().messages:
        assert msg.comment and msg.comment.strip(), f"{msg.name} has no CM_ BO_ comment"
    for name in protocol.CHECKED_FRAMES:
        msg = protocol.message(name)
        crc = msg.get_signal_by_name("Crc")
        counter = msg.get_signal_by_name("Counter")
        assert (crc.start, crc.length, crc.is_signed) == (56, 8, False), name
        assert counter.length == 4 and not counter.is_signed, name


def test_timing_bias_frames():
    """The self-calibration's frames: every signal explained, the value tables the node uses."""
    for name in ("TIMING_BIAS", "TIMING_BIAS_COMMAND"):
        msg = protocol.message(name)
        assert msg.length == 8 and name in protocol.CHECKED_FRAMES
        for sig in msg.signals:
            if sig.name not in ("Counter", "Crc"):
                assert sig.comment and sig.comment.strip(), f"{name}.{sig.name} has no comment"
    assert protocol.choices("TIMING_BIAS", "State") == {"unavailable": 0, "learning": 1,
                                                        "frozen": 2}
    assert protocol.choices("TIMING_BIAS", "Implausible") == {"plausible": 0, "below_floor": 1}
    assert protocol.choices("TIMING_BIAS_COMMAND", "Action") == {
        "query": 0, "learn": 1, "freeze": 2, "reset": 3, "set": 4}
    # BiasSum in microseconds on the wire, as the node's estimate
    data = protocol.encode("TIMING_BIAS_COMMAND", {"Action": 4, "BiasSum": -0.0015, "BootId": 42},
                           counter=7)
    assert protocol.check_ok(protocol.message("TIMING_BIAS_COMMAND").frame_id, data)
    raw = protocol.message("TIMING_BIAS_COMMAND").decode(data, scaling=False)
    assert raw["BiasSum"] == -1500 and raw["Counter"] == 7
    # both commands carry the node's BootId in the same byte
    assert raw["BootId"] == 42 == data[5]
    for name in ("LEG_COMMAND", "TIMING_BIAS_COMMAND"):
        boot = protocol.message(name).get_signal_by_name("BootId")
        assert (boot.start, boot.length) == (40, 8) and boot.comment
    # BiasStd's top value is the "unknown" marker, inside the signal's range
    msg = protocol.message("TIMING_BIAS")
    unknown = msg.encode({"BiasSum": 0, "BiasStd": 0.065535, "Strides": 0, "Stride": 0,
                          "State": 0, "Implausible": 0, "Counter": 0, "Crc": 0}, strict=True)
    assert msg.decode(unknown, scaling=False)["BiasStd"] == 0xFFFF
    # the frame's layout: Implausible in bit 50, between State and Counter
    layout = {s.name: (s.start, s.length, s.is_signed) for s in msg.signals}
    assert layout == {"BiasSum": (0, 16, True), "BiasStd": (16, 16, False),
                      "Strides": (32, 8, False), "Stride": (40, 8, False),
                      "State": (48, 2, False), "Implausible": (50, 1, False),
                      "Counter": (52, 4, False), "Crc": (56, 8, False)}
    below = protocol.encode("TIMING_BIAS", {"BiasSum": -0.0011, "BiasStd": 0.0001, "Strides": 64,
                                            "Stride": 9, "State": 1, "Implausible": 1},
                            counter=3)
    assert below[6] == 0x01 | 0x04 | 0x30  # State 1, Implausible (bit 2), Counter 3
    assert msg.decode(below)["Implausible"] == "below_floor"


def test_node_identity_frame():
    """NODE_IDENTITY: model, robot and firmware version, each field where the firmware packs it."""
    msg = protocol.message("NODE_IDENTITY")
    assert (msg.frame_id, msg.length, msg.senders) == (0x303, 8, ["NODE"])
    layout = {s.name: (s.start, s.length, s.byte_order, s.is_signed) for s in msg.signals}
    assert layout == {
        "ModelId": (0, 16, "little_endian", False),
        "RobotHash": (16, 16, "little_endian", False),
        "FwMajor": (32, 8, "little_endian", False),
        "FwMinor": (40, 8, "little_endian", False),
        "FwPatch": (48, 8, "little_endian", False),
        "Counter": (56, 4, "little_endian", False),
    }
    for sig in msg.signals:
        assert sig.name == "Counter" or sig.comment, f"NODE_IDENTITY.{sig.name} has no comment"
        assert sig.receivers == ["CONTROLLER", "SIM"]
    data = msg.encode({"ModelId": 0x4D74, "RobotHash": 0xBEEF, "FwMajor": 1, "FwMinor": 2,
                       "FwPatch": 3, "Counter": 9}, strict=True)
    assert data == bytes((0x74, 0x4D, 0xEF, 0xBE, 1, 2, 3, 9))


def test_the_sil_watches_every_frame_the_node_sends():
    sent = {m.name for m in protocol.database().messages if m.senders == ["NODE"]}
    assert set(NODE_FRAMES) == sent
