"""PDO engine of the emulated EPOS2: RPDO routing and application (at SYNC for
synchronous RPDOs), TPDOs on SYNC (transmission type 0..240) or on change (254/255)."""

import struct

from canopen.sdo import SdoAbortedError

from sim_plant.epos2_emulator.dictionary import _PACKERS, _READERS, OPERATIONAL


class PdoMixin:
    """PDO part of ``Epos2Emulator``."""

    def _cyclic_routes(self):
        """COB-ID -> RPDO number, or -1 for SYNC, of the frames ``notify`` takes the short
        way in OPERATIONAL; the same outcome as the general dispatch, cached with the OD."""
        routes = dict(self._rpdo_numbers())
        routes[self._od(0x1005, 0) & 0x7FF] = -1  # SYNC is tested before the RPDOs
        for cob in list(routes):  # NMT, SDO and heartbeats keep the general dispatch
            if cob == 0 or cob == 0x600 + self.node_id or 0x701 <= cob <= 0x77F:
                del routes[cob]
        self._od_cache[-30] = routes
        return routes

    def _rpdo_number(self, can_id):
        return self._rpdo_numbers().get(can_id)

    def _rpdo_numbers(self):
        numbers = self._od_cache.get(-12)
        if numbers is None:  # COB-ID -> RPDO number of the enabled RPDOs, until the OD changes
            numbers = {}
            for n in range(3, -1, -1):  # the lowest number wins a shared COB-ID
                cob = self._od(0x1400 + n, 1)
                if not cob & 0x80000000:
                    numbers[cob & 0x7FF] = n
            self._od_cache[-12] = numbers
        return numbers

    def _on_rpdo(self, n, data):
        key = -20 - n  # the RPDO's layout, cached until the OD changes
        layout = self._od_cache.get(key)
        if layout is None:
            entries = self._mapping(0x1600 + n)
            slices, offset = [], 0
            for index, sub, bits in entries:
                slices.append((index, sub, offset, offset + bits // 8))
                offset += bits // 8
            layout = (tuple(slices), sum(bits for _, _, bits in entries) // 8, self._od(0x1400 + n, 2))
            self._od_cache[key] = layout
        slices, total, trans = layout
        if len(data) < total:
            self.ignored_frames += 1  # EPOS2 drops a short RPDO
            return
        values = [(index, sub, data[start:end]) for index, sub, start, end in slices]
        if trans <= 240:
            self._pending_rpdo[n] = values  # applied at the next SYNC
        else:
            self._apply_rpdo(values)

    def _apply_rpdo(self, values):
        for index, sub, raw in values:
            if index == 0x6040:
                self._apply_controlword(int.from_bytes(raw, "little"))
            elif index == 0x2030:
                self.setpoint_mA = int.from_bytes(raw, "little", signed=True)
            else:
                self._od_cache.clear()
                try:
                    self.node.set_data(index, sub, raw)
                except SdoAbortedError:
                    self.ignored_frames += 1

    def _on_sync(self):
        for n in sorted(self._pending_rpdo):
            self._apply_rpdo(self._pending_rpdo.pop(n))
        synced = self._od_cache.get(-11)
        if synced is None:  # the enabled synchronous TPDOs (n, COB-ID, type), until the OD changes
            synced = []
            for n in range(4):
                cob = self._od(0x1800 + n, 1)
                trans = self._od(0x1800 + n, 2)
                if not cob & 0x80000000 and (trans == 0 or 1 <= trans <= 240):
                    synced.append((n, cob & 0x7FF, trans))
            self._od_cache[-11] = synced
        counts = self._sync_count
        for n, cob_id, trans in synced:
            count = counts[n] + 1
            if trans == 0 or count >= trans:
                count = 0
                self._emit(cob_id, self._tpdo_data(n))
            counts[n] = count

    def _tpdo_data(self, n):
        key = -1 - n  # the TPDO's layout lives in the OD cache under a negative key
        layout = self._od_cache.get(key)
        if layout is None:
            entries = []
            readers = []
            whole = "<"
            for index, sub, bits in self._mapping(0x1A00 + n):
                obj = self.node._find_object(index, sub)
                packer = _PACKERS.get(obj.data_type)
                entries.append((index, sub, bits // 8, obj, packer))
                reader = _READERS.get(index)
                if whole is not None and packer is not None and packer.size == bits // 8 and reader is not None:
                    whole += packer.format[1:]
                    readers.append(reader.__get__(self))
                else:
                    whole = None  # not all plain computed integers: go entry by entry
            layout = (entries, struct.Struct(whole) if whole else None, tuple(readers))
            self._od_cache[key] = layout
        entries, whole, readers = layout
        if whole is not None:
            # every entry a computed integer: one pack of what their readers give
            return whole.pack(*[read() for read in readers])
        out = bytearray()
        on_read = self._on_read
        for index, sub, nbytes, obj, packer in entries:
            # the same bytes LocalNode.get_data would return, without its per-call lookups
            value = on_read(index, sub, obj)
            if value is None:
                raw = self.node.get_data(index, sub)
            elif packer is not None:
                raw = packer.pack(value)
            else:
                raw = obj.encode_raw(value)
            out += raw[:nbytes]
        return bytes(out)

    def _event_tpdos(self):
        if self.nmt_state != OPERATIONAL or self.silent:
            return
        event_driven = self._od_cache.get(-10)
        if event_driven is None:  # which TPDOs are event-driven, until the OD changes
            event_driven = [n for n in range(4) if not self._od(0x1800 + n, 1) & 0x80000000
                            and self._od(0x1800 + n, 2) >= 254]
            self._od_cache[-10] = event_driven
        for n in event_driven:
            cob = self._od(0x1800 + n, 1)
            if cob & 0x80000000 or self._od(0x1800 + n, 2) < 254:
                continue
            data = self._tpdo_data(n)
            if self._last_event_tpdo.get(n) != data:
                self._last_event_tpdo[n] = data
                self._emit(cob & 0x7FF, data)

    def _mapping(self, index):
        count = self._od(index, 0)
        out = []
        for sub in range(1, min(count, 8) + 1):
            v = self._od(index, sub)
            out.append((v >> 16, (v >> 8) & 0xFF, v & 0xFF))
        return out
