"""What a MicroPython board runs and has room for, asked before ``robbit deploy``
writes anything.

``PROBE_CODE`` runs on the board through ``mpremote connect PORT exec`` and prints one
line: ``ROBBIT-PROBE name major minor patch mpy heap_total heap_free fs_free
fs_block firmware_bytes machine freq_hz`` (``sys.implementation``, ``gc`` after a
collection, ``os.statvfs`` of the working directory, the bytes of the firmware tree and
main.py / robbit.json a deploy replaces, ``machine.freq()``: 0 where the port has
none). ``check_board`` refuses, with the fix in the message: another MicroPython
release or .mpy format (the board firmware to install is named), a heap smaller than
the firmware needs, a board too small for the control tick (host/mcu_budget: its
free heap under the heap after start-up measured on an emulated Cortex-M / 60 %, or
its clock, where the board reports one, under what the measured tick needs at p99), a
file system without room for the files.

The heap the firmware needs: its .mpy image imported and started took 89,440 bytes
in MicroPython 1.29 (``benchmarks/bench_board_micropython.py``: 71,792 import + 17,600
run objects, the relay seam's ports included); ``MIN_HEAP_BYTES`` adds a margin for
the control loop's own objects and fragmentation.
"""

from __future__ import annotations

import subprocess
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

from host import mcu_budget as MB
from host import micropython_version as V

if TYPE_CHECKING:
    from host.deploy import Entry

MIN_HEAP_BYTES = 96 * 1024
PROBE_TAG = "ROBBIT-PROBE"
PROBE_CODE = (
    "import sys, gc, os\n"
    "gc.collect()\n"
    "def _size(p):\n"
    " try:\n"
    "  m = os.stat(p)\n"
    " except OSError:\n"
    "  return 0\n"
    " if m[0] & 0x4000:\n"
    "  return sum([_size(p + '/' + n) for n in os.listdir(p)])\n"
    " return m[6]\n"
    "try:\n"
    " _s = os.statvfs('.')\n"
    " _free, _blk = _s[0] * _s[4], _s[0]\n"
    "except Exception:\n"
    " _free, _blk = -1, 0\n"
    "_v = sys.implementation.version\n"
    "print('" + PROBE_TAG + "', sys.implementation.name, _v[0], _v[1], _v[2],"
    " getattr(sys.implementation, '_mpy', 0), gc.mem_free() + gc.mem_alloc(), gc.mem_free(), _free, _blk,"
    " _size('firmware') + _size('main.py') + _size('robbit.json'),"
    " getattr(sys.implementation, '_machine', sys.platform).replace(' ', '_'), _freq())\n"
)
PROBE_CODE = PROBE_CODE.replace("_v = sys.implementation.version\n", (
    "def _freq():\n"
    " try:\n"
    "  import machine\n"
    "  f = machine.freq()\n"
    " except Exception:\n"
    "  return 0\n"
    " return f[0] if isinstance(f, tuple) else f\n"  # stm32: (sysclk, hclk, pclk1, pclk2)
    "_v = sys.implementation.version\n"))


class BoardInfo(NamedTuple):
    """What the probe found: ``name`` ('micropython'), ``version``
    (major, minor, patch), ``mpy`` (sys.implementation._mpy, 0 if absent), heap and file
    system bytes (``fs_free`` -1 when unknown), the bytes a deploy replaces, ``machine``,
    the CPU clock ``freq_hz`` (0: the board does not say)."""

    name: str
    version: tuple[int, int, int]
    mpy: int
    heap_total: int
    heap_free: int
    fs_free: int
    fs_block: int
    firmware_bytes: int
    machine: str
    freq_hz: int = 0


class BoardCheckError(RuntimeError):
    """The board cannot take this firmware; the message says what to do."""


def parse_probe(text: str) -> BoardInfo | None:
    """BoardInfo from the probe's output; None when there is no probe line."""
    for line in text.splitlines():
        parts = line.split()
        if len(parts) >= 12 and parts[0] == PROBE_TAG:
            try:
                n = [int(v) for v in parts[2:11]]
            except ValueError:
                return None
            freq = int(parts[12]) if len(parts) > 12 and parts[12].isdigit() else 0
            return BoardInfo(parts[1], (n[0], n[1], n[2]), n[3], n[4], n[5], n[6], n[7], n[8], parts[11], freq)
    return None


def probe_board(port: str, mpremote: str, runner: Callable[..., subprocess.CompletedProcess[Any]] = subprocess.run,
                timeout_s: float = 60.0) -> BoardInfo:
    """Run the probe on the board at ``port``; BoardCheckError when no board answers."""
    from host.deploy import command_text

    argv = [mpremote, "connect", port, "exec", PROBE_CODE]
    devs = "`%s devs`" % command_text(mpremote)  # as the user can type it (mpremote may not be on PATH)
    try:
        r = runner(argv, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise BoardCheckError("no answer from a board on %s within %.0f s (is a MicroPython board plugged in "
                              "and not busy? %s lists the ports)" % (port, timeout_s, devs)) from None
    except OSError as e:
        raise BoardCheckError("cannot run %s: %s" % (mpremote, e)) from None
    text = (r.stdout or "") + (r.stderr or "")
    if r.returncode != 0:
        raise BoardCheckError("no MicroPython board on %s: %s (check the cable and the port; %s "
                              "lists the boards)" % (port, text.strip().splitlines()[-1] if text.strip() else
                                                     "mpremote exit status %d" % r.returncode, devs))
    info = parse_probe(text)
    if info is None:
        raise BoardCheckError("the device on %s did not answer the probe like a MicroPython board: %r"
                              % (port, text.strip()[:200]))
    return info


def needed_bytes(entries: Sequence[Entry], block: int) -> int:
    """File system bytes the entries take: each file and folder rounded up to blocks."""
    if block <= 0:
        return sum(e.size for e in entries)
    dirs = set()
    for e in entries:
        parts = e.target.split("/")[:-1]
        for k in range(1, len(parts) + 1):
            dirs.add("/".join(parts[:k]))
    files = sum(-(-e.size // block) * block for e in entries)
    return files + len(dirs) * block


def requirements(entries: Sequence[Entry]) -> list[str]:
    """Lines naming what a board needs for these entries (the dry run prints them)."""
    total = sum(e.size for e in entries)
    return ["board firmware needed: MicroPython %s.x (sys.implementation), .mpy %s; %s"
            % (V.release_text(), V.mpy_abi_text(), V.board_firmware_hint()),
            "board memory needed: heap >= %d bytes (%d KiB), file system >= %d bytes free for %d files"
            % (MIN_HEAP_BYTES, MIN_HEAP_BYTES // 1024, total, len(entries)),
            "board needed for the 1 kHz tick: free heap >= %d bytes, CPU >= %d MHz (at %.1f cycles per "
            "instruction; measured on an emulated Cortex-M, issue 27)"
            % (MB.heap_needed_bytes(), -(-MB.clock_needed_hz(MB.MEASURED_TICK_INSTRUCTIONS_P99) // 1_000_000),
               MB.CYCLES_PER_INSTRUCTION)]


def tick_budget_refusal(info: BoardInfo) -> str | None:
    """Why the board cannot hold the 1 kHz tick (a sentence), or None: its free heap
    against the heap after start-up measured on the emulated Cortex-M (within 60 %),
    its clock (where it reports one) against what the measured tick needs at p99
    (within 50 % of the period at ``MB.CYCLES_PER_INSTRUCTION``)."""
    heap = MB.heap_needed_bytes()
    if info.heap_free < heap:
        return ("the board has %d bytes of free heap; the firmware's heap after start-up is %d bytes (measured on an "
                "emulated Cortex-M, issue 27) and must stay within %d %% of it: %d bytes needed. Use a board with "
                "more RAM (README: the smallest board that holds the tick)"
                % (info.heap_free, MB.MEASURED_HEAP_AFTER_START_BYTES, MB.HEAP_BUDGET * 100, heap))
    clock = MB.clock_needed_hz(MB.MEASURED_TICK_INSTRUCTIONS_P99)
    if 0 < info.freq_hz < clock:
        return ("the board's CPU runs at %d MHz; the control tick takes %d instructions at p99 (measured on an "
                "emulated Cortex-M, issue 27), %.2f ms at %.1f cycles per instruction there, over the %.1f ms budget "
                "(%d %% of the 1 ms period): %d MHz needed. Use a faster board (README: the smallest board that "
                "holds the tick)" % (info.freq_hz // 1_000_000, MB.MEASURED_TICK_INSTRUCTIONS_P99,
                                     MB.projected_ms(MB.MEASURED_TICK_INSTRUCTIONS_P99, info.freq_hz),
                                     MB.CYCLES_PER_INSTRUCTION, MB.TICK_BUDGET * MB.TICK_PERIOD_S * 1e3,
                                     MB.TICK_BUDGET * 100, -(-clock // 1_000_000)))
    return None


def check_board(info: BoardInfo, entries: Sequence[Entry], compiled: bool = True) -> BoardInfo:
    """BoardCheckError naming the fix when the board cannot take ``entries``."""
    if info.name != "micropython":
        raise BoardCheckError("the board runs %s, not MicroPython; %s" % (info.name, V.board_firmware_hint()))
    board_mpy = V.mpy_abi_text(info.mpy) if info.mpy else "unknown"
    if not V.same_release(info.version) or (compiled and info.mpy & 0x3FF != V.MPY_VERSION | (V.MPY_SUB_VERSION << 8)):
        raise BoardCheckError("the board runs MicroPython %d.%d.%d (.mpy %s); this firmware is built for MicroPython "
                              "%s (.mpy %s): %s" % (info.version + (board_mpy, V.release_text(), V.mpy_abi_text(),
                                                                    V.board_firmware_hint())))
    if info.heap_total < MIN_HEAP_BYTES:
        raise BoardCheckError("the board has a %d-byte heap; the firmware needs at least %d bytes (%d KiB): use a "
                              "board with more RAM (a pyboard v1.1 has 192 KB)" % (
                                  info.heap_total, MIN_HEAP_BYTES, MIN_HEAP_BYTES // 1024))
    budget_refusal = tick_budget_refusal(info)
    if budget_refusal:
        raise BoardCheckError(budget_refusal)
    if info.fs_free >= 0:
        need = needed_bytes(entries, info.fs_block)
        have = info.fs_free + info.firmware_bytes  # the old firmware tree is removed first
        if need > have:
            raise BoardCheckError("the board's file system has %d bytes free (%d more once the old firmware is "
                                  "removed); the firmware needs %d: free space on the board (mpremote fs rm) or "
                                  "use an SD card" % (info.fs_free, info.firmware_bytes, need))
    return info
