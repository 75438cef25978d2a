# cython: annotation_typing=False
"""PDO engine of the emulated EPOS2 (``PdoEngine``, a part of ``Epos2Emulator``): RPDO
routing and application (at SYNC for synchronous RPDOs), TPDOs on SYNC (transmission
type 0..240) or on change (254/255), and the drive's refusals of PDO configuration
writes (CiA 301: no change while OPERATIONAL or to a valid PDO's COB-ID or mapping,
only mappable objects, at most 64 bits).

What it derives from the objects (routes, layouts) lives in the dictionary's cache
under negative keys, so that it is dropped with the values it came from.

(``annotation_typing=False``: see dictionary.py.)
"""

from __future__ import annotations

import struct
from collections.abc import Callable

from canopen.sdo import SdoAbortedError

from sim_plant.epos2_emulator.dictionary import (
    ABORT_DEVICE_STATE,
    ABORT_NMT_STATE,
    ABORT_NOT_MAPPABLE,
    ABORT_PDO_LENGTH,
    ABORT_VALUE_RANGE,
    ABORT_VALUE_TOO_HIGH,
    OPERATIONAL,
    DriveDictionary,
)


class PdoEngine:
    """RPDOs in, TPDOs out, for one emulated drive (see module docstring).

    ``emit(can_id, data)`` sends a frame; ``nmt_state()`` is the drive's NMT state.
    ``ignored_frames`` counts the RPDOs it dropped (too short) and the mapped values
    the store refused.
    """

    def __init__(self, dictionary: DriveDictionary, emit: Callable[[int, bytes], None], node_id: int,
                 nmt_state: Callable[[], int]) -> None:
        self.dictionary = dictionary
        self.node_id = node_id
        self.ignored_frames = 0
        self._cache = dictionary.cache  # the same dict, never rebound: cleared in place
        self._od = dictionary.value
        self._emit = emit
        self._nmt_state = nmt_state
        self.reset()
        for base in (0x1400, 0x1600, 0x1800, 0x1A00):
            for index in range(base, base + 4):
                dictionary.writers[index] = self._check_config_write

    def reset(self) -> None:
        """Power-on: no RPDO waiting for its SYNC, SYNC counts and change detection anew."""
        self.pending_rpdo: dict[int, list] = {}
        self._sync_count = [0, 0, 0, 0]  # SYNCs since each TPDO was last sent
        self._last_event_tpdo: dict[int, bytes] = {}

    def drop_pending(self) -> None:
        """Forget the synchronous RPDOs waiting for their SYNC (NMT reset communication)."""
        self.pending_rpdo = {}

    # -- RPDOs -----------------------------------------------------------------------
    def cyclic_routes(self) -> dict[int, int]:
        """COB-ID -> RPDO number, or -1 for SYNC, of the frames the drive takes the short
        way in OPERATIONAL; the same outcome as the general dispatch, cached with the OD."""
        routes = dict(self._rpdo_numbers())
        routes[self._od(0x1005, 0) & 0x7FF] = -1  # SYNC is tested before the RPDOs
        for cob in list(routes):  # NMT, SDO and heartbeats keep the general dispatch
            if cob == 0 or cob == 0x600 + self.node_id or 0x701 <= cob <= 0x77F:
                del routes[cob]
        self._cache[-30] = routes
        return routes

    def rpdo_number(self, can_id: int) -> int | None:
        """The number (0..3) of the enabled RPDO on ``can_id``, or None."""
        return self._rpdo_numbers().get(can_id)

    def _rpdo_numbers(self):
        numbers = self._cache.get(-12)
        if numbers is None:  # COB-ID -> RPDO number of the enabled RPDOs, until the OD changes
            numbers = {}
            for n in range(3, -1, -1):  # the lowest number wins a shared COB-ID
                cob = self._od(0x1400 + n, 1)
                if not cob & 0x80000000:
                    numbers[cob & 0x7FF] = n
            self._cache[-12] = numbers
        return numbers

    def on_rpdo(self, n: int, data: bytes) -> None:
        """RPDO ``n`` arrived with ``data``: applied now, or at the next SYNC if synchronous."""
        key = -20 - n  # the RPDO's layout, cached until the OD changes
        layout = self._cache.get(key)
        if layout is None:
            entries = self.dictionary.mapping(0x1600 + n)
            spans: list[tuple[int, int, int, int]] = []
            offset = 0
            for index, sub, bits in entries:
                spans.append((index, sub, offset, offset + bits // 8))
                offset += bits // 8
            layout = (tuple(spans), sum(bits for _, _, bits in entries) // 8, self._od(0x1400 + n, 2))
            self._cache[key] = layout
        slices, total, trans = layout
        if len(data) < total:
            self.ignored_frames += 1  # EPOS2 drops a short RPDO
            return
        values = [(index, sub, data[start:end]) for index, sub, start, end in slices]
        if trans <= 240:
            self.pending_rpdo[n] = values  # applied at the next SYNC
        else:
            self._apply_rpdo(values)

    def _apply_rpdo(self, values):
        direct = self.dictionary.direct_writers
        for index, sub, raw in values:
            writer = direct.get(index)
            if writer is not None:
                writer(raw)
            else:
                self._cache.clear()
                try:
                    self.dictionary.node.set_data(index, sub, raw)
                except SdoAbortedError:
                    self.ignored_frames += 1

    # -- SYNC and TPDOs --------------------------------------------------------------
    def on_sync(self) -> None:
        """A SYNC: the pending synchronous RPDOs apply, the synchronous TPDOs due go out."""
        pending = self.pending_rpdo
        for n in sorted(pending):
            self._apply_rpdo(pending.pop(n))
        synced = self._cache.get(-11)
        if synced is None:  # the enabled synchronous TPDOs (n, COB-ID, type), until the OD changes
            synced = []
            for n in range(4):
                cob = self._od(0x1800 + n, 1)
                trans = self._od(0x1800 + n, 2)
                if not cob & 0x80000000 and (trans == 0 or 1 <= trans <= 240):
                    synced.append((n, cob & 0x7FF, trans))
            self._cache[-11] = synced
        counts = self._sync_count
        for n, cob_id, trans in synced:
            count = counts[n] + 1
            if trans == 0 or count >= trans:
                count = 0
                self._emit(cob_id, self.tpdo_data(n))
            counts[n] = count

    def tpdo_data(self, n: int) -> bytes:
        """The payload of TPDO ``n`` now (the values its mapping names, packed)."""
        cache = self._cache
        key = -1 - n  # the TPDO's layout lives in the OD cache under a negative key
        layout = cache.get(key)
        if layout is None:
            layout = self._tpdo_layout(n)
            cache[key] = layout
        entries, whole, readers = layout
        if whole is not None:
            # every entry a computed integer: one pack of what their readers give
            return whole.pack(*[read() for read in readers])
        out = bytearray()
        d = self.dictionary
        on_read = d.on_read
        for index, sub, nbytes, obj, packer in entries:
            # the same bytes LocalNode.get_data would return, without its per-call lookups
            value = on_read(index, sub, obj)
            if value is None:
                raw = d.node.get_data(index, sub)
            elif packer is not None:
                raw = packer.pack(value)
            else:
                raw = obj.encode_raw(value)
            out += raw[:nbytes]
        return bytes(out)

    def _tpdo_layout(self, n):
        # (entries, one struct for the whole payload or None, the readers it packs)
        d = self.dictionary
        entries = []
        readers = []
        whole = "<"
        for index, sub, bits in d.mapping(0x1A00 + n):
            obj = d.find(index, sub)
            packer = d.packers.get(obj.data_type)
            entries.append((index, sub, bits // 8, obj, packer))
            reader = d.readers.get(index)
            if whole is not None and packer is not None and packer.size == bits // 8 and reader is not None:
                whole += packer.format[1:]
                readers.append(reader)
            else:
                whole = None  # not all plain computed integers: go entry by entry
        return (entries, struct.Struct(whole) if whole else None, tuple(readers))

    def event_tpdos(self) -> None:
        """Send the event-driven TPDOs (254/255) whose payload changed (in OPERATIONAL)."""
        od = self._od
        event_driven = self._cache.get(-10)
        if event_driven is None:  # which TPDOs are event-driven, until the OD changes
            event_driven = [n for n in range(4) if not od(0x1800 + n, 1) & 0x80000000
                            and od(0x1800 + n, 2) >= 254]
            self._cache[-10] = event_driven
        for n in event_driven:
            cob = od(0x1800 + n, 1)
            if cob & 0x80000000 or od(0x1800 + n, 2) < 254:
                continue
            data = self.tpdo_data(n)
            if self._last_event_tpdo.get(n) != data:
                self._last_event_tpdo[n] = data
                self._emit(cob & 0x7FF, data)

    # -- configuration writes --------------------------------------------------------
    def _check_config_write(self, index, sub, value):
        # an SDO download of a PDO's communication (0x14xx/0x18xx) or mapping (0x16xx/0x1Axx)
        if self._nmt_state() == OPERATIONAL:
            raise SdoAbortedError(ABORT_NMT_STATE)
        is_mapping = 0x1600 <= index <= 0x1603 or 0x1A00 <= index <= 0x1A03
        is_tx = index >= 0x1800
        if not is_mapping:
            if sub == 2 and not (value <= 240 or value >= (252 if is_tx else 254)):
                raise SdoAbortedError(ABORT_VALUE_RANGE)
            if sub == 1:
                current = self._od(index, 1)
                # CiA 301: the COB-ID of a valid PDO cannot change; disable it first
                if not current & 0x80000000 and not value & 0x80000000 and (value & 0x7FF) != (current & 0x7FF):
                    raise SdoAbortedError(ABORT_VALUE_RANGE)
            return
        comm = (0x1800 if is_tx else 0x1400) + (index & 0x3)
        if not self._od(comm, 1) & 0x80000000:
            raise SdoAbortedError(ABORT_DEVICE_STATE)  # mapping a valid PDO
        if sub == 0:
            self._check_mapping_count(index, value, is_tx)

    def _check_mapping_count(self, index, value, is_tx):
        # sub 0 of a mapping enables its first ``value`` entries: each must be mappable
        # and readable (TPDO) or writable (RPDO), 64 bits in all
        if value > 8:
            raise SdoAbortedError(ABORT_VALUE_TOO_HIGH)
        total = 0
        for s in range(1, value + 1):
            entry = self._od(index, s)
            m_index, m_sub, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
            try:
                obj = self.dictionary.find(m_index, m_sub)
            except SdoAbortedError:
                raise SdoAbortedError(ABORT_NOT_MAPPABLE)
            if not obj.pdo_mappable or len(obj) != bits:
                raise SdoAbortedError(ABORT_NOT_MAPPABLE)
            if is_tx and not obj.readable or not is_tx and not obj.writable:
                raise SdoAbortedError(ABORT_NOT_MAPPABLE)
            total += bits
        if total > 64:
            raise SdoAbortedError(ABORT_PDO_LENGTH)
