# Compiled copy only (sim_plant/accel.py): the shaft the drive steps at every substep and
# the robot the rig asks at every tick, as extension types with untyped object slots
# (Python semantics unchanged); the instance __dict__ takes any other attribute.
cdef class PlantShaft:
    cdef public object plant, motor_torque_Nm, flywheel_torque_Nm, frozen_angle_rad, angle_offset_rad
    cdef public object driven_s, driven_max_s, driven_stretches, bearing_friction_Nms
    cdef dict __dict__

cdef class SimulatedRobot:
    cdef public object sc, plant, shaft, drive, brake, _block, _engagements_seen
    cdef dict __dict__
