"""Brake link framing: shared vectors, resynchronisation, fuzzing (Python side)."""

import binascii
import json
import pathlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware.brake import protocol as P
from sim_plant.brake_emulator import BoardCore, ServoParams

VECTORS = json.loads((pathlib.Path(__file__).parent / "vectors" / "brake_frames.json").read_text())


def parse_all(data, parser=None):
    parser = parser or P.FrameParser()
    frames = []
    for b in data:
        parser.push(b)
        while parser.next_frame():
            frames.append((parser.msg_type, parser.seq, bytes(parser.payload[: parser.length])))
    return frames, parser


def test_crc_matches_standard_check_value_and_independent_oracle():
    assert P.crc16(b"123456789", 0, 9) == 0x29B1  # CRC-16/CCITT-FALSE catalogue check
    for v in VECTORS["crc"]:
        data = bytes.fromhex(v["data_hex"])
        assert P.crc16(data, 0, len(data)) == v["crc"] == binascii.crc_hqx(data, 0xFFFF)


@pytest.mark.parametrize("v", VECTORS["frames"], ids=lambda v: v["name"])
def test_frame_vectors_encode_and_decode(v):
    payload = bytes.fromhex(v["payload_hex"])
    frame = P.encode(v["type"], v["seq"], payload)
    assert frame.hex() == v["frame_hex"]
    assert frame[0] == P.START and frame[1] == len(payload)
    assert binascii.crc_hqx(frame[1:-2], 0xFFFF) == frame[-2] | frame[-1] << 8
    out = bytearray(P.MAX_FRAME)
    n = P.encode_into(out, v["type"], v["seq"], payload, len(payload))
    assert bytes(out[:n]) == frame
    frames, parser = parse_all(frame)
    assert frames == [(v["type"], v["seq"], payload)]
    assert parser.errors == 0 and parser.skipped_bytes == 0


def test_encode_refuses_bad_sizes():
    assert P.encode_into(bytearray(7), P.T_PING, 1, b"abc", 3) == -1  # needs 9 bytes
    assert P.encode_into(bytearray(32), P.T_PING, 1, bytes(9), 9) == -1
    with pytest.raises(ValueError, match="payload too long"):
        P.encode(P.T_PING, 1, bytes(9))


@pytest.mark.parametrize("v", VECTORS["streams"], ids=lambda v: v["name"])
def test_stream_vectors_resynchronise_and_count(v):
    frames, parser = parse_all(bytes.fromhex(v["stream_hex"]))
    assert frames == [(f["type"], f["seq"], bytes.fromhex(f["payload_hex"])) for f in v["frames"]]
    assert (parser.crc_errors, parser.length_errors, parser.skipped_bytes) == (
        v["crc_errors"], v["length_errors"], v["skipped_bytes"])


def test_truncated_frame_is_dropped_and_next_frame_found():
    ack = P.encode(P.T_ACK, 3, bytes([1, 0, 0, 0, 0]))
    ping = P.encode(P.T_PING, 4)
    frames, parser = parse_all(ack[:-3] + ping)
    assert frames == [(P.T_PING, 4, b"")]
    assert parser.crc_errors == 1


def test_get_u30_keeps_board_time_modulo_ticks_period():
    buf = bytearray(4)
    P.put_u32(buf, 0, 0xFFFFFFF0)
    assert P.get_u30(buf, 0) == 0xFFFFFFF0 % (1 << 30)
    P.put_u32(buf, 0, 123456)
    assert P.get_u30(buf, 0) == 123456


@pytest.mark.parametrize("v", VECTORS["boards"], ids=lambda v: v["name"])
def test_board_scenarios_python_core(v):
    core = BoardCore(ServoParams(**v["config"]))
    assert not core.out and not core.servo_writes  # nothing before setup()
    core.begin(v["boot_us"])
    for step in v["steps"]:
        t = step["t_us"]
        if not step.get("receive_first"):
            core.update(t)
        core.receive(bytes.fromhex(step["rx_hex"]), t)
        core.update(t)
    assert bytes(core.out).hex() == v["expected_hex"]
    assert [list(w) for w in core.servo_writes] == v["servo_writes"]


def test_board_engage_release_timing_follows_pulse_and_travel_model():
    """The semantics behind the 'engage_release' vector, recomputed from the model."""
    v = next(b for b in VECTORS["boards"] if b["name"] == "engage_release")
    cfg, boot = v["config"], v["boot_us"]
    frames, _ = parse_all(bytes.fromhex(v["expected_hex"]))
    by = {(t, s): pl for t, s, pl in frames}
    period, us_per_deg = cfg["pulse_period_us"], cfg["us_per_deg"]
    rx_engage = 30000
    t_act = boot + ((rx_engage - boot) // period + 1) * period  # next pulse after reception
    ack = by[(P.T_ACK, 2)]
    assert ack[0] == P.T_ENGAGE and int.from_bytes(ack[1:], "little") == t_act
    ip = int.from_bytes(by[(P.T_IN_PLACE, 2)][1:], "little")
    assert ip - t_act == cfg["engage_travel_deg"] * us_per_deg
    hb = by[(P.T_HEARTBEAT, 1)]
    assert int.from_bytes(hb[:4], "little") == 5000 and hb[6] == 0


@settings(max_examples=300)
@given(st.binary(max_size=400))
def test_arbitrary_bytes_never_raise_and_found_frames_are_valid(data):
    frames, parser = parse_all(data)
    for t, s, pl in frames:
        assert P.encode(t, s, pl) in data  # only bytes that really were a good frame
    assert parser.frames == len(frames)
    assert parser.skipped_bytes <= len(data)


@settings(max_examples=300)
@given(
    st.binary(max_size=60),
    st.integers(0, 255),
    st.integers(0, 255),
    st.binary(max_size=P.MAX_PAYLOAD),
    st.binary(max_size=60),
    st.integers(1, 17),
)
def test_valid_frame_in_garbage_is_found(before, msg_type, seq, payload, after, chunk):
    frame = P.encode(msg_type, seq, payload)
    # trailing filler completes any false candidate that started inside `before`
    stream = before + frame + after + bytes(P.MAX_FRAME)
    parser = P.FrameParser()
    frames = []
    for i in range(0, len(stream), chunk):  # chunking must not matter
        more, _ = parse_all(stream[i:i + chunk], parser)
        frames += more
    assert (msg_type, seq, payload) in frames


def test_a_retry_is_answered_in_the_sketchs_order():
    """Issue 28.8: the retry branch flushes what is due as the sketch's does: a retry
    that meets an IN_PLACE due but unsent gets ACK, IN_PLACE, and only then the
    HEARTBEAT of the PING behind it (the C++ core runs the same vector)."""
    v = next(b for b in VECTORS["boards"] if b["name"] == "retry_answers_in_order")
    frames, _ = parse_all(bytes.fromhex(v["expected_hex"]))
    assert [(t, s) for t, s, _ in frames] == [
        (P.T_READY, 0), (P.T_ACK, 1), (P.T_ACK, 1), (P.T_IN_PLACE, 1), (P.T_HEARTBEAT, 1),
        (P.T_ACK, 1), (P.T_IN_PLACE, 1), (P.T_HEARTBEAT, 2)]
