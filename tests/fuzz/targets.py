"""Fuzz targets shared by the hypothesis suite (tests/fuzz/test_*.py, CI profile) and
the soak (benchmarks/soak.py, >= 100,000 inputs each).

Each target is ``gen(rng) -> input`` and ``check(input)``: ``check`` raises
AssertionError when an invariant fails (safe state lost, a misleading result) and any
other exception is a crash. Inputs come from a ``random.Random`` so that one generator
serves both (hypothesis passes its own seeded Random). The brake frames use only the
public functions of ``firmware.brake.protocol`` (encode, FrameParser, expected_length,
the type constants), so a change of the frame layout keeps these working.
"""

import random

from firmware.brake import codes
from firmware.brake import protocol as P
from firmware.brake.client import BrakeClient, BrakeConfig
from firmware.epos2.client import BUSY, DONE, FAILED, RUNNING, Epos2Client, Epos2Config
from firmware.measurement import Measurement
from firmware.ports import ERR_LINK

BOARD_TYPES = (P.T_READY, P.T_ACK, P.T_IN_PLACE, P.T_HEARTBEAT, P.T_NAK)
HOST_TYPES = (P.T_ENGAGE, P.T_RELEASE, P.T_PING, P.T_CONFIG)


# -- brake frames --------------------------------------------------------------------
def _frame(rng, types):
    t = rng.choice(types) if rng.random() < 0.85 else rng.randrange(256)
    n = P.expected_length(t) if rng.random() < 0.8 and P.expected_length(t) >= 0 else rng.randrange(P.MAX_PAYLOAD + 1)
    return P.encode(t, rng.randrange(256), bytes(rng.randrange(256) for _ in range(n)))


def brake_stream(rng, types=BOARD_TYPES, max_parts=12):
    """Bytes a brake link might carry: good frames, mutated frames (bit flips,
    truncations, duplicates), stray START bytes and garbage."""
    out = bytearray()
    for _ in range(rng.randrange(1, max_parts + 1)):
        k = rng.random()
        if k < 0.45:
            out += _frame(rng, types)
        elif k < 0.7:
            f = bytearray(_frame(rng, types))
            for _ in range(rng.randrange(1, 3)):
                f[rng.randrange(len(f))] ^= 1 << rng.randrange(8)
            out += f[:rng.randrange(1, len(f) + 1)] if rng.random() < 0.5 else f
        elif k < 0.85:
            out += bytes(rng.choice((P.START, 0, 0xFF, rng.randrange(256))) for _ in range(rng.randrange(1, 20)))
        else:
            out += out[-rng.randrange(1, 30):] if out else bytes([P.START])  # a replay of what came before
    return bytes(out)


def parse_all(data):
    """Frames (type, seq, payload) the Python parser finds in ``data``, and its counters."""
    p = P.FrameParser()
    frames = []
    for b in data:
        p.push(b)
        while p.next_frame():
            frames.append((p.msg_type, p.seq, bytes(p.payload[:p.length])))
    return frames, (p.frames, p.crc_errors, p.length_errors, p.skipped_bytes)


def gen_brake_parser(rng):
    pre = brake_stream(rng) if rng.random() < 0.7 else b""
    planted = (rng.randrange(256), rng.randrange(256), bytes(rng.randrange(256) for _ in range(rng.randrange(9))))
    return pre, planted, brake_stream(rng) if rng.random() < 0.7 else b""


def check_brake_parser(case):
    """Never raises; every frame reported re-encodes to bytes present in the input;
    a good frame after any garbage is found (resynchronisation)."""
    pre, (t, seq, payload), post = case
    good = P.encode(t, seq, payload)
    data = pre + good + post
    frames, counters = parse_all(data)
    for ft, fs, fp in frames:
        assert len(fp) <= P.MAX_PAYLOAD
        assert P.encode(ft, fs, fp) in data, "a frame the input does not hold"
    assert counters[0] == len(frames)
    # the planted frame is found at the latest once a false candidate that began in the
    # garbage before it is complete (MAX_FRAME more bytes), unless that candidate had a
    # valid CRC by chance (2**-16): then it was reported as a frame of its own
    tail = bytes(P.MAX_FRAME)
    alone, _ = parse_all(pre + good + tail)
    assert (t, seq, payload) in alone or len(alone) > len(parse_all(pre + tail)[0]), "planted frame lost"


class _BytePort:
    """A byte port (this target's seam): hands out ``rx`` in chunks, records writes."""

    def __init__(self, rx, chunk=7, fail_at=None):
        self.rx = bytearray(rx)
        self.chunk = chunk
        self.tx = bytearray()
        self.fail_at = fail_at
        self.reads = 0

    def readinto(self, buf):
        self.reads += 1
        if self.fail_at is not None and self.reads >= self.fail_at:
            return ERR_LINK
        n = min(len(buf), self.chunk, len(self.rx))
        buf[:n] = self.rx[:n]
        del self.rx[:n]
        return n

    def write(self, buf, n):
        self.tx += bytes(buf[:n])
        return n


def gen_brake_client(rng):
    stream = P.encode(P.T_READY, 0, bytes([P.PROTOCOL_VERSION, 1, 0, 0, 0, 0])) + brake_stream(rng, max_parts=20)
    commands = [(rng.randrange(len(stream) + 1), rng.random() < 0.5) for _ in range(rng.randrange(4))]
    fail_at = rng.randrange(1, 60) if rng.random() < 0.1 else None
    return stream, sorted(commands), rng.randrange(1, 16), fail_at


def check_brake_client(case):
    """The host side of the brake link: arbitrary board bytes never raise, the fault
    code is a known one, and after ``safe()`` the client never sends ENGAGE."""
    stream, commands, chunk, fail_at = case
    port = _BytePort(stream, chunk, fail_at)
    client = BrakeClient(port, BrakeConfig())
    meas = Measurement()
    now = 0
    ci = 0
    while port.rx or now < 200000:
        consumed = len(stream) - len(port.rx)
        while ci < len(commands) and commands[ci][0] <= consumed:
            client.command(now, commands[ci][1])
            ci += 1
        client.poll(now, meas)
        now += 1000
        if now > 2000000:
            break
    assert meas.brake_fault == client.fault and client.fault_name()
    assert client.fault in _known_brake_faults(), client.fault
    mark = len(port.tx)
    client.safe(now)
    for _ in range(50):  # retries included: none may be an engage
        now += 20000
        client.poll(now, meas)
    sent, _ = parse_all(bytes(port.tx[mark:]))
    assert all(t != P.T_ENGAGE for t, _, _ in sent), "ENGAGE sent after safe()"


def _known_brake_faults():
    return {getattr(codes, n) for n in dir(codes) if n.startswith("FAULT_")}


# -- EPOS2 client frames -----------------------------------------------------------
NODE = 1
IDS = (0x000, 0x080, 0x081, 0x181, 0x281, 0x201, 0x581, 0x601, 0x701, 0x77F, 0x182, 0x7FF)


class _CanPort:
    """A CAN port (this target's seam): queued frames in, every sent frame recorded."""

    def __init__(self):
        self.rx = []
        self.sent = []

    def send(self, can_id, data, n):
        self.sent.append((can_id, bytes(data[:n])))
        return 0

    def recv_into(self, msg):
        if not self.rx:
            return False
        can_id, dlc, data = self.rx.pop(0)
        msg[0] = can_id
        msg[1] = dlc
        msg[2][:len(data)] = data
        return True


def _can_frame(rng):
    cid = rng.choice(IDS) if rng.random() < 0.8 else rng.randrange(0x800)
    n = rng.randrange(9)
    data = bytes(rng.randrange(256) for _ in range(n))
    if cid == 0x581 and rng.random() < 0.5:  # SDO answers that look right
        data = bytes([rng.choice((0x43, 0x4B, 0x4F, 0x60, 0x80)), rng.choice((0x41, 0x60, 0x00, 0x10)),
                      rng.choice((0x60, 0x10, 0x64)), rng.randrange(4)]) + bytes(rng.randrange(256) for _ in range(4))
    dlc = n if rng.random() < 0.95 else rng.randrange(-2, 16)
    return cid, dlc, data


def gen_epos2(rng):
    return [_can_frame(rng) for _ in range(rng.randrange(1, 40))], rng.random() < 0.5


def _running_client(port):
    client = Epos2Client(port, Epos2Config(node_id=NODE))
    client.start_up(0)
    client.startup.step = len(client.startup.script) - 1  # straight to FINISH: as if commissioned
    client.start_up_step(0, Measurement())
    assert client.phase == RUNNING
    return client


def check_epos2_running(case):
    """Random frames while running: read never raises, current never beyond the limit,
    and ``safe()`` always sends the disable word with zero current (the safe state)."""
    frames, _ = case
    port = _CanPort()
    client = _running_client(port)
    meas = Measurement()
    now = 1000
    lim = client.config.current_limit_mA
    for f in frames:
        port.rx.append(f)
        client.read(now, meas)
        client.write(now, lim * 3)  # the client clamps every setpoint
        now += 1000
    assert meas.drive_fault == client.fault
    mark = len(port.sent)
    client.safe(now)
    rpdo = [d for cid, d in port.sent[mark:] if cid == 0x201]
    assert rpdo and int.from_bytes(rpdo[-1][0:2], "little") == client.config.disable_controlword, rpdo
    assert int.from_bytes(rpdo[-1][2:4], "little", signed=True) == 0
    for cid, d in port.sent:
        if cid == 0x201 and len(d) >= 4:
            assert abs(int.from_bytes(d[2:4], "little", signed=True)) <= lim


def check_epos2_commissioning(case):
    """Random frames during start-up: never raises, ends (DONE / FAILED) in bounded
    steps, and commands no current while commissioning."""
    frames, _ = case
    port = _CanPort()
    client = Epos2Client(port, Epos2Config(node_id=NODE))
    meas = Measurement()
    client.start_up(0)
    now = 0
    r = BUSY
    frames = list(frames)
    for _ in range(20000):
        if frames:
            port.rx.append(frames.pop(0))
        r = client.start_up_step(now, meas)
        if r != BUSY:
            break
        now += 1000 if frames else 10000  # then on to the timeouts, 10 ms a step
    assert r in (DONE, FAILED), "start-up still busy after 20 s of virtual time"
    for cid, d in port.sent:
        if cid == 0x201 and len(d) >= 4:
            assert int.from_bytes(d[2:4], "little", signed=True) == 0, "current while commissioning"
    return r


# -- lab configurations ----------------------------------------------------------------
def _value(rng, depth=0, known_bad=True):
    k = rng.randrange(12)
    if k == 0:
        return rng.choice((float("inf"), float("-inf"), float("nan"), -0.0, 1e308, 5e-324) if known_bad
                          else (float("nan"), -0.0, 1e308, 5e-324))
    if k == 1:
        return rng.choice((0, -1, 1, 2 ** 63, -(2 ** 63), 10 ** rng.randrange(1, 400 if known_bad else 300)))
    if k == 2:
        return rng.choice(("", "pcan", "slcan", "virtual", "\x00", "é" * 3, "x" * (5000 if known_bad else 500),
                           "/dev/null"))
    if k == 3:
        return rng.choice((True, False))
    if k == 4 and depth < 3:
        return [_value(rng, depth + 1, known_bad) for _ in range(rng.randrange(4))]
    if k == 5 and depth < 3:
        return {rng.choice(("a", "torque_Nm", "port")): _value(rng, depth + 1, known_bad)
                for _ in range(rng.randrange(3))}
    return rng.uniform(-1e4, 1e4) if k < 9 else rng.randrange(-100000, 2000000)


def gen_lab_config(rng, known_bad=True):
    """A lab configuration table; ``known_bad=False`` leaves out the value classes of
    the known crashes (infinities, integers beyond a float, 5,000-character strings)."""
    from host.lab_config import SCHEMA

    fields = {s: list(f) for s, f in SCHEMA.items()}
    fields["control"] = ["torque_Nm", "impulse_limit_Nms", "tick_period_us", "stale_after_us", "current_margin_mA",
                         "brake_latency_ms", "gear_ratio", "nonsense"]
    data = {}
    for _ in range(rng.randrange(0, 8)):
        s = rng.choice(list(fields) + ["bogus"])
        if rng.random() < 0.05:
            data[s] = _value(rng, 0, known_bad)  # a section that is not a table
            continue
        sec = data.setdefault(s, {})
        if not isinstance(sec, dict):
            continue
        name = rng.choice(fields.get(s, ["x"]))
        sec[name] = _value(rng, 0, known_bad)
    return data


def check_lab_config(data):
    """Any table: a valid LabConfig or one ConfigError line naming the field."""
    from firmware.config import ConfigError
    from host.lab_config import LabConfig

    try:
        cfg = LabConfig(data)
    except ConfigError as e:
        msg = str(e)
        assert msg and "\n" not in msg and len(msg) < 2000, msg[:300]
        return "refused"
    assert 0 < cfg.control.tick_period_us
    return "accepted"


# -- slcan lines -------------------------------------------------------------------
def gen_slcan_line(rng):
    k = rng.random()
    if k < 0.3:
        cid = rng.randrange(0x800)
        n = rng.randrange(9)
        line = ("t%03X%d" % (cid, n) + "".join("%02X" % rng.randrange(256) for _ in range(n))).encode()
        if rng.random() < 0.7:  # then damage it
            i = rng.randrange(len(line))
            line = line[:i] + bytes([rng.randrange(256)]) + line[i + 1:] if rng.random() < 0.5 else line[:i]
    elif k < 0.5:
        line = rng.choice(b"tTrRdDbBxzZ") .to_bytes(1, "big") + bytes(rng.choice(b"0123456789ABCDEFxyz\xff\x80")
                                                                    for _ in range(rng.randrange(12)))
    else:
        line = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 40)))
    return line.replace(b"\r", b"").replace(b"\a", b"")


class SlcanRig:
    """python-can's real slcan interface on a pty with our CanBusPort (one for many inputs)."""

    def __init__(self):
        import os
        import tty

        import can

        from host.ports.can_port import CanBusPort

        self.os = os
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.bus = can.Bus(interface="slcan", channel=os.ttyname(self.slave), bitrate=1000000, sleep_after_open=0)
        self.port = CanBusPort(self.bus)
        self.msg = [0, 0, bytearray(8)]
        self.n = 0

    def check(self, line):
        """One damaged line, then a good frame: recv_into never raises and the good frame
        arrives (a hang is a line that wedges the receive path)."""
        import time

        self.n += 1
        sentinel = self.n & 0x7FF
        self.os.write(self.master, line + b"\r" + (b"t%03X0\r" % sentinel))
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            if self.port.recv_into(self.msg) and self.msg[0] == sentinel and self.msg[1] == 0:
                return
        raise TimeoutError("the frame after %r never arrived" % line)

    def close(self):
        try:
            self.bus.shutdown()
        finally:
            self.os.close(self.master)
            self.os.close(self.slave)


TARGETS = {
    "brake_frames_python": (gen_brake_parser, check_brake_parser),
    "brake_client_python": (gen_brake_client, check_brake_client),
    "epos2_client_running": (gen_epos2, check_epos2_running),
    "epos2_client_commissioning": (gen_epos2, check_epos2_commissioning),
    "lab_configuration": (gen_lab_config, check_lab_config),
}


def rng_for(seed):
    return random.Random(seed)
