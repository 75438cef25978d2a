# Compiled copy only (sim_plant/accel.py): the current loop's classes as extension types,
# every attribute an untyped object slot (Python semantics unchanged), read as a struct
# field at each 1 ms substep; the instance __dict__ takes any other attribute.
cdef class FreeShaft:
    cdef public object inertia_kgm2, gear, friction_Nms, rel_angle_rad, rel_speed_rad_s
    cdef public object motor_torque_Nm, flywheel_torque_Nm
    cdef dict __dict__

cdef class MotorModel:
    cdef public object cfg, shaft, _od, on_overcurrent, runaway_mA, _exp_dt, _exp_gain, setpoint_mA
    cdef public object current_mA, _oc_time_s, _counts_offset, _prev_counts, next_sample_s, _vel_rpm
    cdef public object _vel_hist, _cur_hist
    cdef dict __dict__
