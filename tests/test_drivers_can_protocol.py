"""The bench DBC, the cantools codec and the vectorised streaming-frame codec (checked against cantools)."""

from __future__ import annotations

import binascii
from typing import cast

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.can import Codec, ProtocolError, StreamCodec, load_database, parse_amplitude
from drivers.can.errors import InvalidSetpoint
from drivers.can.protocol import MAX_SENSOR_NODES, crc16, dbc_path
from drivers.can.stream_codec import crc16_batch


def test_dbc_is_shipped_and_every_frame_is_can_fd() -> None:
    assert dbc_path().is_file()
    db = load_database()
    ids = [m.frame_id for m in db.messages]
    assert len(ids) == len(set(ids))
    assert all(m.is_fd for m in db.messages)
    names = {m.name for m in db.messages}
    for n in range(1, MAX_SENSOR_NODES + 1):
        assert {f"SENSOR_ACC_{n}", f"SENSOR_IMU_{n}", f"SENSOR_ACK_{n}", f"SENSOR_HEARTBEAT_{n}"} <= names
    for name in ("SHAKER_CMD", "SHAKER_ACK", "SHAKER_STATUS", "SHAKER_HEARTBEAT", "SHAKER_ALARM", "STAGE_CMD",
                 "STAGE_STATUS", "HOST_HEARTBEAT"):
        assert name in names
    assert db.get_message_by_name("SENSOR_ACC_1").length == 64
    # alarms win arbitration over commands, commands over streams, streams over heartbeats
    assert db.get_message_by_name("SHAKER_ALARM").frame_id < db.get_message_by_name("SHAKER_CMD").frame_id
    assert db.get_message_by_name("SHAKER_CMD").frame_id < db.get_message_by_name("SENSOR_ACC_1").frame_id
    assert db.get_message_by_name("SENSOR_ACC_1").frame_id < db.get_message_by_name("SHAKER_HEARTBEAT").frame_id


def test_codec_round_trip_and_errors() -> None:
    c = Codec()
    msg = c.encode("SHAKER_CMD", {"Seq": 7, "Command": "SINE_SWEEP", "Axis": "Y", "Unit": "G", "Amplitude": 0.5,
                                  "FreqStart": 1.0, "FreqEnd": 100.0, "Rate": 2.0, "Spacing": "LOG"})
    assert msg.is_fd and len(msg.data) == 64 and not msg.is_extended_id
    f = c.decode(msg)
    assert f.name == "SHAKER_CMD"
    assert f.signals["Seq"] == 7 and f.signals["Command"] == "SINE_SWEEP" and f.signals["Axis"] == "Y"
    assert f.signals["Amplitude"] == pytest.approx(0.5)
    with pytest.raises(ProtocolError, match="unknown signal"):
        c.encode("SHAKER_CMD", {"Bogus": 1})
    with pytest.raises(ProtocolError, match="not in the DBC"):
        c.decode(can.Message(arbitration_id=0x7FF, data=bytes(8), is_fd=True))
    with pytest.raises(ProtocolError, match="bytes, expected"):
        c.decode(can.Message(arbitration_id=msg.arbitration_id, data=bytes(10), is_fd=True, is_extended_id=False))


@pytest.mark.parametrize("text, value, unit", [("0.5g", 0.5, "g"), ("2mm", 2.0, "mm"), ("1deg", 1.0, "deg"),
                                               (" 1.5e-1 g", 0.15, "g")])
def test_parse_amplitude(text: str, value: float, unit: str) -> None:
    a = parse_amplitude(text)
    assert a.value == pytest.approx(value) and a.unit == unit


@pytest.mark.parametrize("text", ["0.5", "g", "-1g", "0g", "2 inch", "1e999g"])
def test_parse_amplitude_rejects(text: str) -> None:
    with pytest.raises(InvalidSetpoint) as exc:
        parse_amplitude(text)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("n", [1, 7, 255, 256, 1000])
def test_crc_batch_matches_binascii(n: int) -> None:
    rng = np.random.default_rng(n)
    data = rng.integers(0, 256, (n, 64), dtype=np.uint8)
    ref = [binascii.crc_hqx(bytes(row[:62]), 0xFFFF) for row in data]
    assert crc16_batch(data).tolist() == ref
    assert crc16(bytes(data[0])) == ref[0]


@pytest.mark.parametrize("gyro", [False, True])
def test_stream_codec_matches_cantools_frame_by_frame(gyro: bool) -> None:
    codec = StreamCodec.for_node(5, gyro)
    msg = codec.message
    s = codec.samples_per_frame
    assert s == (4 if gyro else 8)
    rng = np.random.default_rng(3)
    n = 300
    acc = rng.normal(0.0, 60.0, (n, s, 3))
    gy = rng.normal(0.0, 3.0, (n, s, 3)) if gyro else None
    counter = (np.arange(n) * s + 2**32 - 500) % 2**32
    data = codec.encode(counter, np.arange(n) * 8000 + 2**32 - 30_000, 1000.0, acc, gy)
    dec = codec.decode(data)
    assert dec.crc_ok.all()
    for i in range(n):
        ref = cast("dict[str, float]", msg.decode(bytes(data[i]), decode_choices=False))
        assert dec.counter[i] == ref["Counter"] and dec.timestamp_us[i] == ref["Timestamp"]
        assert dec.nsamples[i] == ref["NSamples"] and dec.flags[i] == ref["Flags"]
        assert dec.period_us[i] == pytest.approx(ref["Period"])
        assert ref["Crc"] == crc16(bytes(data[i]))
        for k in range(s):
            for j, ax in enumerate("XYZ"):
                assert dec.accel[i, k, j] == pytest.approx(ref[f"Acc{ax}_{k}"], abs=1e-12)
                if gyro:
                    assert dec.gyro is not None
                    assert dec.gyro[i, k, j] == pytest.approx(ref[f"Gyr{ax}_{k}"], abs=1e-12)
    # quantisation to the DBC's LSB, nothing worse
    lo, hi = -32768 * codec.accel_scale, 32767 * codec.accel_scale
    assert np.abs(dec.accel - np.clip(acc, lo, hi)).max() <= codec.accel_scale / 2 + 1e-9


@settings(max_examples=40, deadline=None)
@given(st.binary(min_size=64, max_size=64), st.booleans())
def test_stream_decoder_reads_any_payload_like_cantools(payload: bytes, gyro: bool) -> None:
    codec = StreamCodec.for_node(2, gyro)
    dec = codec.decode(np.frombuffer(payload, dtype=np.uint8).reshape(1, 64))
    ref = cast("dict[str, float]", codec.message.decode(payload, decode_choices=False))
    assert dec.counter[0] == ref["Counter"] and dec.flags[0] == ref["Flags"]
    assert dec.accel[0, -1, 2] == pytest.approx(ref[f"AccZ_{codec.samples_per_frame - 1}"], abs=1e-12)
    assert bool(dec.crc_ok[0]) == (ref["Crc"] == crc16(payload))


def test_encode_clips_and_flags_saturation() -> None:
    codec = StreamCodec.for_node(1, True)
    acc = np.zeros((2, 4, 3))
    gy = np.zeros((2, 4, 3))
    acc[0, 2, 1] = 1e4          # beyond the wire range on y
    gy[1, 0, 2] = -1e3          # gyro z
    dec = codec.decode(codec.encode([0, 4], [0, 4000], 1000.0, acc, gy))
    assert dec.flags.tolist() == [2, 32]
    assert dec.accel[0, 2, 1] == pytest.approx(codec.accel_range)
