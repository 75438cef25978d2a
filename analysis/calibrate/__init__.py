"""Calibration: the simulator's plant fitted to a robot's own recordings (issue 25).

One job per module: ``record`` (what a run gives the fit, in SI units), ``drive`` (the
flywheel's torque per ampere over its inertia and the bearing loss, from the charges),
``brake`` (servo travel time, pin wait and impulse of each engagement), ``body`` (the
rigid body's inertias, CoM offset and friction, by replaying each run in the numba
plant and fitting the tracked pose), ``stats`` (uncertainties and what the data
support), ``figure`` (tracked pose and flywheel speed against the simulations).
The run folders are read and the plant file is written above this layer (hil.calibrate).
"""
