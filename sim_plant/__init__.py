"""The simulated robot: physics, reduced model, analysis, sweeps, device emulators."""

from sim_plant.accel import install_finder

# compiled copies of the per-tick modules, where they match their source (sim_plant.accel)
install_finder()
