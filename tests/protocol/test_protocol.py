"""The DBC and the check value: the contract every participant on the bus relies on."""

from slipsense.host import protocol


def test_crc8_check_string():
    # The catalogued check value of CRC-8/SAE-J1850 (reveng catalogue).
    assert protocol.crc8_sae_j1850(b"123456789") == 0x4B


def test_checked_frame_roundtrip_and_corruption_detected():
    signals = {"PhiTd": 2.0, "LegLengthTd": 0.95, "Stride": 7}
    data = protocol.encode("LEG_COMMAND", signals, counter=3)
    assert protocol.check_ok(0x100, data)
    decoded = protocol.message("LEG_COMMAND").decode(data)
    assert abs(decoded["PhiTd"] - 2.0) < 1e-4 and decoded["Counter"] == 3
    corrupted = bytes([data[0] ^ 0x01]) + data[1:]
    assert not protocol.check_ok(0x100, corrupted)


def test_every_frame_fits_classic_can():
    for msg in protocol.database().messages:
        assert msg.length <= 8 and msg.frame_id < 0x800
