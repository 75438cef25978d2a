"""firmware/brake on MicroPython itself: mpy-cross, and the real interpreter (Node/wasm)
running the vectors and an allocation count of the client's tick path.

Missing node or mpy-cross skips locally but fails under CI=true.
"""

import json
import os
import pathlib
import shutil
import subprocess

import pytest

from firmware.brake import protocol as P
from tests.support.need import need

ROOT = pathlib.Path(__file__).resolve().parent.parent
MPY_CROSS = ROOT / ".venv" / "bin" / "mpy-cross"
MP_MJS = ROOT / "tools/micropython/node_modules/@micropython/micropython-webassembly-pyscript/micropython.mjs"
VECTORS = json.loads((ROOT / "tests" / "vectors" / "brake_frames.json").read_text())
FIRMWARE_FILES = ["firmware/__init__.py", "firmware/compat.py", "firmware/ticks.py", "firmware/ports.py",
                  "firmware/brake/__init__.py", "firmware/brake/protocol.py", "firmware/brake/codes.py",
                  "firmware/brake/client.py"]


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "firmware" / "brake").glob("*.py")))
def test_mpy_cross_compiles(name):
    need(MPY_CROSS.exists(), "mpy-cross not available")
    r = subprocess.run([str(MPY_CROSS), "-o", os.devnull, str(ROOT / "firmware" / "brake" / name)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr


RUNNER = """
import { loadMicroPython } from %(mjs)s;
import fs from "fs";
const job = JSON.parse(fs.readFileSync(process.argv[2], "utf8"));
const mp = await loadMicroPython({heapsize: 1 << 20, stdout: (t) => process.stdout.write(t + "\\n")});
for (const [path, text] of Object.entries(job.files)) {
  const parts = path.split("/");
  let dir = "";
  for (const p of parts.slice(0, -1)) { dir += "/" + p; try { mp.FS.mkdir(dir); } catch (e) {} }
  mp.FS.writeFile("/" + path, text);
}
try { mp.runPython(job.main); } catch (e) { console.error(e.message); process.exit(1); }
"""

MAIN = """
import sys
sys.path.insert(0, "/")
import gc
from firmware.brake import protocol as P
from firmware.brake import codes
from firmware.brake.client import BrakeClient, BrakeConfig

out = bytearray(P.MAX_FRAME)
for t, s, pl, fr in VEC:
    n = P.encode_into(out, t, s, pl, len(pl))
    assert bytes(out[:n]) == fr, "encode %r" % fr
    p = P.FrameParser()
    got = 0
    for b in fr:
        p.push(b)
        while p.next_frame():
            got += 1
            assert p.msg_type == t and p.seq == s and bytes(p.payload[:p.length]) == pl
    assert got == 1
for stream, want in STREAMS:
    p = P.FrameParser()
    found = []
    for b in stream:
        p.push(b)
        while p.next_frame():
            found.append((p.msg_type, p.seq))
    assert found == want, "stream %r" % stream
print("vectors ok")


class Meas:
    def __init__(self):
        self.brake_engaged = 0
        self.brake_fault = 0


class InstantBoard:
    # allocation-free byte port: answers ENGAGE/RELEASE with ACK + IN_PLACE, PING with
    # HEARTBEAT carrying the commanded state (the client checks it)
    def __init__(self):
        self.state = 0
        self.q = bytearray(512)
        self.n = 0
        self.pl = bytearray(8)
        self.frame = bytearray(P.MAX_FRAME)

    def _reply(self, t, seq, n):
        k = P.encode_into(self.frame, t, seq, self.pl, n)
        i = 0
        while i < k and self.n < 512:
            self.q[self.n] = self.frame[i]
            self.n += 1
            i += 1

    def write(self, buf, n):
        t = buf[2]
        seq = buf[3]
        if t == P.T_PING:
            i = 0
            while i < 6:
                self.pl[i] = 0
                i += 1
            self.pl[6] = self.state
            self._reply(P.T_HEARTBEAT, seq, 7)
        else:
            self.state = P.STATE_ENGAGED if t == P.T_ENGAGE else 0
            self.pl[0] = t
            self.pl[1] = seq
            self._reply(P.T_ACK, seq, 5)
            self._reply(P.T_IN_PLACE, seq, 5)
        return n

    def readinto(self, buf):
        k = self.n if self.n < len(buf) else len(buf)
        i = 0
        while i < k:
            buf[i] = self.q[i]
            i += 1
        j = k
        while j < self.n:
            self.q[j - k] = self.q[j]
            j += 1
        self.n -= k
        return k


def run(client, meas, now, ticks):
    engage = False
    i = 0
    while i < ticks:
        now += 1000
        if i % 50 == 0:
            engage = not engage
            client.command(now, engage)
        client.poll(now, meas)
        i += 1
    return now


board = InstantBoard()
board._reply(P.T_READY, 0, 6)
client = BrakeClient(board, BrakeConfig(heartbeat_period_us=20000))
meas = Meas()
now = run(client, meas, 0, 200)  # warm up: READY, first commands
assert client.ready and client.fault == 0, client.fault
frames0 = client.parser.frames


def measure(now):
    # locals only: a new global would grow the module dict inside the window
    gc.collect()
    before = gc.mem_alloc()
    run(client, meas, now, 4000)
    return gc.mem_alloc() - before


alloc = measure(now)
assert client.fault == 0 and client.parser.frames > frames0 + 100, (client.fault, client.parser.frames)
print("frames", client.parser.frames - frames0, "retries", client.retries)
print("alloc_bytes", alloc)
"""


def test_real_micropython_runs_vectors_and_client_tick_allocates_nothing(tmp_path):
    node = shutil.which("node")
    need(node is not None and MP_MJS.exists(), "node with the MicroPython wasm package not available")
    vec = [(v["type"], v["seq"], bytes.fromhex(v["payload_hex"]), bytes.fromhex(v["frame_hex"]))
           for v in VECTORS["frames"]]
    streams = [(bytes.fromhex(s["stream_hex"]), [(f["type"], f["seq"]) for f in s["frames"]])
               for s in VECTORS["streams"]]
    main = "VEC = %r\nSTREAMS = %r\n" % (vec, streams) + MAIN
    job = {"files": {f: (ROOT / f).read_text() for f in FIRMWARE_FILES}, "main": main}
    (tmp_path / "job.json").write_text(json.dumps(job))
    runner = tmp_path / "run.mjs"
    runner.write_text(RUNNER % {"mjs": json.dumps(MP_MJS.as_uri())})
    r = subprocess.run([node, str(runner), str(tmp_path / "job.json")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "vectors ok" in r.stdout
    alloc = [int(line.split()[1]) for line in r.stdout.splitlines() if line.startswith("alloc_bytes")]
    assert alloc == [0], r.stdout
    assert P.T_ACK  # the CPython codec is the same module the interpreter just ran
