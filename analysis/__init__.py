"""The paper's science: reduced model, return map, fixed points, stability, the cube of
eq. 21, sweeps of the full model (local pool or Dask) and the figures.

Imports only ``sim_plant.physics`` of the simulated robot (one physics for the HIL plant
and the batch sweeps); nothing of the devices, the harness or the command line.
"""
