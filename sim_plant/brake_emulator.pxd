# Compiled copy only (sim_plant/accel.py): the brake twin's per-tick classes as extension
# types. Every attribute is an untyped object slot (Python semantics unchanged: any
# value, no C conversion), read as a struct field instead of a dictionary look-up; the
# instance __dict__ takes any other attribute. Properties of the class (never_ack,
# host_timeout_us, block_inserted ...) must not be declared here.
cdef class BoardCore:
    cdef public object host_timeout_us, released_deg, engaged_deg, travel_deg, us_per_deg, period_us
    cdef public object fw_version, out, parser, stalled, stale_frames, drop_commands, servo_writes
    cdef public object t_ref, p0, t0, target, commanded, last_seq, cmd_ref, ping_seq, last_type
    cdef public object t_act, t_ip, ack_due, ip_due, ack_sent, ip_sent, last_rx, host_lost, _stall_pos
    cdef dict __dict__

cdef class BrakeEmulator:
    cdef public object servo, boot_delay_us, setup_us, reply_ns, core, _ticks, t_us, _t_ns, _rx, _tx
    cdef public object _out, vanished, hung, host_silent, resets, bytes_lost_in_boot, _reset_t
    cdef public object _ready_ns, booting
    cdef dict __dict__
