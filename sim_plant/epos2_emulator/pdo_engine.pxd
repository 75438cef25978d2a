# Compiled copy only (sim_plant/accel.py): the PDO engine as an extension type, every
# attribute an untyped object slot (Python semantics unchanged), read as a struct field
# at each RPDO and SYNC; the instance __dict__ takes any other attribute.
cdef class PdoEngine:
    cdef public object dictionary, node_id, ignored_frames, _cache, _od, _emit, _nmt_state
    cdef public object pending_rpdo, _sync_count, _last_event_tpdo
    cdef dict __dict__
