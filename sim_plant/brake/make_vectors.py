"""Regenerate tests/vectors/brake_frames.json: ``python -m sim_plant.brake.make_vectors``.

Only after a deliberate protocol change: the C++ test then checks that
firmware/arduino_brake still agrees byte for byte. CRCs come from an independent
implementation (binascii.crc_hqx), the frame layout is asserted here too.
"""

from __future__ import annotations

import binascii
import json
import pathlib
from typing import Any

from firmware.brake import protocol as P
from sim_plant.brake_emulator import BoardCore, ServoParams

def crc_ref(b: bytes) -> int:  # independent oracle: binascii's CRC-CCITT with init 0xFFFF
    return binascii.crc_hqx(b, 0xFFFF)

crc = []
for d in [b"123456789", b"", b"\x00", b"\xff\xff", bytes(range(16))]:
    crc.append({"data_hex": d.hex(), "crc": crc_ref(d)})

frames: list[dict[str, Any]] = []
def fr(name: str, t: int, seq: int, pl: bytes) -> None:
    f = P.encode(t, seq, pl)
    assert binascii.crc_hqx(f[1:-2], 0xFFFF) == f[-2] | f[-1] << 8
    frames.append({"name": name, "type": t, "seq": seq, "payload_hex": pl.hex(), "frame_hex": f.hex()})
fr("engage", P.T_ENGAGE, 1, b"")
fr("release", P.T_RELEASE, 2, b"")
fr("ping", P.T_PING, 255, b"")
fr("config", P.T_CONFIG, 7, bytes([90, 150, 40]))
fr("ready", P.T_READY, 0, bytes([1, 1]) + (1000000).to_bytes(4, "little"))
fr("ack", P.T_ACK, 1, bytes([1]) + (0xFFFFFFF0).to_bytes(4, "little"))
fr("in_place", P.T_IN_PLACE, 1, bytes([1]) + (123456).to_bytes(4, "little"))
fr("heartbeat", P.T_HEARTBEAT, 3, (5000).to_bytes(4, "little") + (2).to_bytes(2, "little") + bytes([3]))
fr("nak", P.T_NAK, 9, bytes([1, 0x42]))
fr("resync", P.T_RESYNC, 4, b"")
fr("synced", P.T_SYNCED, 4, (777777).to_bytes(4, "little") + bytes([0, 130]))
fr("max_payload", 0x42, 0xA5, bytes([0xA5] * 8))

def parse(stream: bytes) -> tuple[list[dict[str, Any]], Any]:
    p = P.FrameParser(); out = []
    for b in stream:
        p.push(b)
        while p.next_frame():
            out.append({"type": p.msg_type, "seq": p.seq, "payload_hex": bytes(p.payload[:p.length]).hex()})
    return out, p

E = P.encode
streams: list[dict[str, Any]] = []
def st(name: str, s: bytes, expect_frames: list[tuple[int, int]]) -> None:
    got, p = parse(s)
    assert [(g["type"], g["seq"]) for g in got] == expect_frames, (name, got)
    streams.append({"name": name, "stream_hex": s.hex(), "frames": got,
                    "crc_errors": p.crc_errors, "length_errors": p.length_errors, "skipped_bytes": p.skipped_bytes})
ping = E(P.T_PING, 5); eng = E(P.T_ENGAGE, 6)
ack = E(P.T_ACK, 6, bytes([1, 1, 2, 3, 4]))
st("garbage_before", b"\x00\x11\xff\x42" + ping, [(3, 5)])
st("back_to_back", ping + eng + ack, [(3, 5), (1, 6), (0x82, 6)])
bad = bytearray(ping); bad[-1] ^= 0x01
st("wrong_crc_then_good", bytes(bad) + eng, [(1, 6)])
st("truncated_then_good", ack[:5] + eng, [(1, 6)])
st("start_in_garbage_swallows_frame", b"\xa5\x05\x10" + eng + b"\x00" * 8, [(1, 6)])
st("bad_length", b"\xa5\x20" + ping, [(3, 5)])
st("start_bytes_only", b"\xa5" * 5 + eng, [(1, 6)])
st("flipped_type", eng[:2] + bytes([eng[2] ^ 4]) + eng[3:] + ping, [(3, 5)])

# board scenarios: BoardCore output for inputs at board times (run by the C++ BrakeBoard too)
# a step is (t_us, rx) or (t_us, rx, 1): 1 receives before the update, as the sketch's
# loop does when bytes and a due reply meet in one pass (else update, receive, update)
def scenario(name: str, cfg: dict[str, int], boot_us: int, steps: list[tuple[int, bytes] | tuple[int, bytes, int]]
             ) -> dict[str, Any]:
    core = BoardCore(ServoParams(**cfg)); core.out.clear(); core.servo_writes.clear()
    core.begin(boot_us)
    rows = []
    for t, rx, *first in steps:
        if not first:
            core.update(t)
        core.receive(rx, t); core.update(t)
        rows.append(dict({"t_us": t, "rx_hex": rx.hex()}, **({"receive_first": 1} if first else {})))
    return {"name": name, "config": cfg, "boot_us": boot_us,
            "steps": rows,
            "expected_hex": bytes(core.out).hex(),
            "servo_writes": [[t, a] for t, a in core.servo_writes]}
cfg = dict(released_deg=90, engaged_deg=150, engage_travel_deg=40, us_per_deg=3167, pulse_period_us=20000)
boards = []
boards.append(scenario("engage_release", cfg, 1000, [
    (5000, E(P.T_PING, 1)), (30000, E(P.T_ENGAGE, 2)), (60000, b""), (200000, b""),
    (230000, E(P.T_RELEASE, 3)), (260000, b""), (400000, b"")]))
boards.append(scenario("retry_deduplicated", cfg, 0, [
    (10000, E(P.T_ENGAGE, 9)), (15000, E(P.T_ENGAGE, 9)), (25000, E(P.T_ENGAGE, 9)),
    (200000, b""), (210000, E(P.T_ENGAGE, 9))]))
# issue 28.8: a retry arriving with the IN_PLACE due but not sent yet, a PING behind it:
# the answers in the sketch's order, ACK, IN_PLACE, then HEARTBEAT
boards.append(scenario("retry_answers_in_order", cfg, 0, [
    (10000, E(P.T_ENGAGE, 1)), (15000, E(P.T_ENGAGE, 1), 1), (20000, b""),
    (150000, E(P.T_ENGAGE, 1) + E(P.T_PING, 1), 1), (160000, E(P.T_ENGAGE, 1) + E(P.T_PING, 2), 1)]))
boards.append(scenario("bad_input", dict(cfg, released_deg=120, engaged_deg=60, engage_travel_deg=30), 0, [
    (1000, b"\x00\xa5\x01" + E(P.T_PING, 4)), (2000, E(0x42, 5)), (3000, E(P.T_ENGAGE, 6, b"\x01")),
    (4000, E(P.T_ACK, 7, bytes(5))), (5000, E(P.T_CONFIG, 8, bytes([200, 60, 30]))),
    (6000, E(P.T_CONFIG, 9, bytes([100, 40, 30]))), (30000, E(P.T_ENGAGE, 10)),
    (31000, E(P.T_CONFIG, 11, bytes([100, 40, 30]))), (35000, E(P.T_PING, 12)), (200000, E(P.T_PING, 13))]))
boards.append(scenario("supersede_and_reverse", cfg, 0, [
    (10000, E(P.T_ENGAGE, 1)), (12000, E(P.T_RELEASE, 2)), (50000, E(P.T_ENGAGE, 3)),
    (90000, E(P.T_RELEASE, 4)), (400000, b"")]))
boards.append(scenario("host_silence_releases", cfg, 0, [
    (10000, E(P.T_ENGAGE, 1)), (300000, b""), (505000, b""), (520000, b""), (700000, E(P.T_PING, 2)),
    (720000, E(P.T_ENGAGE, 1)), (900000, b"")]))
# the sequence windows (issue 16): a replayed or delayed ENGAGE is refused, a replayed
# PING unanswered, a stale RELEASE still releases, a window reset after host silence
boards.append(scenario("stale_and_replayed_rejected", cfg, 0, [
    (5000, E(P.T_PING, 1)), (30000, E(P.T_ENGAGE, 2)), (200000, b""), (230000, E(P.T_RELEASE, 3)),
    (260000, E(P.T_ENGAGE, 2)), (270000, E(P.T_PING, 1)), (280000, E(P.T_PING, 2)),
    (290000, E(P.T_ENGAGE, 3)), (300000, E(P.T_ENGAGE, 130)), (420000, E(P.T_ENGAGE, 131)),
    (440000, E(P.T_RELEASE, 100)), (460000, E(P.T_PING, 3)), (470000, E(P.T_RELEASE, 0)),
    (1200000, b""), (1210000, E(P.T_ENGAGE, 1)), (1400000, E(P.T_PING, 200))]))
# issue 28.5: a forged ENGAGE far ahead moves the window, the host's commands are stale
# (a stale RELEASE still releases); a forged CONFIG is taken; RESYNC (any SEQ, even with
# a command pending) releases, restores the built-in geometry and starts both windows over
boards.append(scenario("forged_then_resync", cfg, 0, [
    (5000, E(P.T_PING, 1)), (30000, E(P.T_ENGAGE, 2)), (200000, E(P.T_ENGAGE, 120)),
    (230000, E(P.T_RELEASE, 3)), (400000, E(P.T_ENGAGE, 4)), (450000, E(P.T_CONFIG, 121, bytes([80, 20, 30]))),
    (460000, E(P.T_PING, 2)), (600000, E(P.T_RESYNC, 1, b"\x00")), (610000, E(P.T_RESYNC, 1)),
    (620000, E(P.T_ENGAGE, 4)), (630000, E(P.T_RESYNC, 2)), (640000, E(P.T_PING, 2)),
    (900000, E(P.T_ENGAGE, 5)), (1100000, E(P.T_PING, 3))]))
boards.append(scenario("board_time_wraps", cfg, 0xFFFF0000, [
    (0xFFFFF000, E(P.T_ENGAGE, 1)), (0x00030000, b""), (0x00040000, E(P.T_PING, 2))]))

doc = {"about": "Brake link test vectors (firmware/arduino_brake/README.md), read by tests/test_brake_protocol.py "
                "and firmware/arduino_brake/test_brake_protocol.cpp. CRC-16/CCITT-FALSE values were checked "
                "against binascii.crc_hqx; board scenarios are the Python BoardCore's output for the inputs, "
                "which the C++ BrakeBoard must reproduce byte for byte.",
       "crc": crc, "frames": frames, "streams": streams, "boards": boards}
OUT = pathlib.Path(__file__).resolve().parents[2] / "tests" / "vectors" / "brake_frames.json"


def main() -> None:
    OUT.write_text(json.dumps(doc, indent=1))
    print("wrote %s: %d frames, %d streams, %d board scenarios" % (OUT, len(frames), len(streams), len(boards)))


if __name__ == "__main__":
    main()
