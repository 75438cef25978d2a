"""The board's budget on a microcontroller: the tick's instructions, the heap, and what
a board needs to hold them (issue 27).

The figures come from the board firmware run inside MicroPython on an emulated
Cortex-M under ``-icount shift=0`` (host/mcu_runtime.py, benchmarks/bench_board_mcu.py):
``time.ticks_us()`` in the guest counts thousands of instructions. A projection to a
real board multiplies instructions by ``CYCLES_PER_INSTRUCTION`` (the slow end of the
1.1-1.5 that ``../shared/mcu/README.md`` gives for MicroPython's interpreter on a
Cortex-M4 running from flash behind the STM32's ART accelerator) and divides by the
board's clock.

``MEASURED_TICK_INSTRUCTIONS_P99`` and ``MEASURED_HEAP_AFTER_START_BYTES`` are the
bench's figures on the Cortex-M3 (mps2-an385, ``bench_board_mcu.py --duration 2``);
``robbit deploy`` (host/board_probe.check_board) refuses a board whose clock or heap
cannot hold them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

PYBOARD_HZ = 168_000_000  # STM32F405 on a PYBv1.1
CYCLES_PER_INSTRUCTION = 1.5
CYCLES_PER_INSTRUCTION_RANGE = (1.1, 1.5)
INSTRUCTIONS_PER_US = 1000  # -icount shift=0: 1 ns of virtual time per instruction
TICK_PERIOD_S = 1e-3
TICK_BUDGET = 0.5  # the tick at p99 within 50 % of the period
HEAP_BUDGET = 0.6  # the heap after start-up within 60 % of the board's free heap

# bench_board_mcu.py --duration 2 on mps2-an385, 2026-12-22 on e1439be (see benchmarks/README.md):
# the larger of the two heap layouts measured (the counts depend on where the code lands)
MEASURED_TICK_INSTRUCTIONS_P99 = 416_000
MEASURED_HEAP_AFTER_START_BYTES = 114_720


def percentile(values: Sequence[int], q: int) -> int:
    """The ``q``-th percentile of ``values`` (nearest rank below, as the bench takes it)."""
    v = sorted(values)
    return v[min(len(v) - 1, (len(v) * q) // 100)]


def projected_ms(instructions: float, hz: float = PYBOARD_HZ, cpi: float = CYCLES_PER_INSTRUCTION) -> float:
    """Milliseconds ``instructions`` take on a core at ``hz`` with ``cpi`` cycles each."""
    return instructions * cpi / hz * 1e3


def clock_needed_hz(instructions: float, cpi: float = CYCLES_PER_INSTRUCTION) -> float:
    """The clock [Hz] at which ``instructions`` fit the tick budget (50 % of 1 ms)."""
    return instructions * cpi / (TICK_BUDGET * TICK_PERIOD_S)


def heap_needed_bytes(after_start_bytes: int = MEASURED_HEAP_AFTER_START_BYTES) -> int:
    """The free heap [bytes] a board needs for the heap after start-up within 60 % of it."""
    return int(-(-after_start_bytes // HEAP_BUDGET))


def summary_figures(tick_cost_us: Sequence[int], heap_free_at_boot: int, heap: dict[str, int] | None) -> dict[str, Any]:
    """summary.json's figures of a run on the emulated board: ``tick_cost_us`` per control
    tick in virtual us (1000 instructions each), the heap at boot and the traced heap
    (host/board_relay.MicroPythonBoard.heap, None: not traced)."""
    out: dict[str, Any] = {"board_cycles_per_instruction": CYCLES_PER_INSTRUCTION,
                           "board_heap_free_at_boot_bytes": heap_free_at_boot}
    if tick_cost_us:
        p99 = percentile(tick_cost_us, 99) * INSTRUCTIONS_PER_US
        out.update(board_tick_instructions_p50=percentile(tick_cost_us, 50) * INSTRUCTIONS_PER_US,
                   board_tick_instructions_p99=p99,
                   board_tick_instructions_max=max(tick_cost_us) * INSTRUCTIONS_PER_US,
                   board_tick_projected_p99_ms=round(projected_ms(p99), 3))
    if heap:
        out.update(board_heap_after_start_bytes=heap["live_max_bytes"], board_heap_peak_bytes=heap["peak_bytes"])
    return out
