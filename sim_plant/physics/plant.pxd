# Compiled copy only (sim_plant/accel.py): Plant as an extension type, every attribute an
# untyped object slot (Python semantics unchanged), read as a struct field. The instance
# __dict__ takes any other attribute; a method is replaced on an instance, or in a
# subclass, not on the class (an extension type's methods are fixed).
cdef class Plant:
    cdef public object params, shape, dt_s, _p, _tab, _s, _m, _eng, _t_goal_s, engagements, engagement_details
    cdef dict __dict__
