"""The hardware-in-the-loop harness: wiring, clocks, scenarios, faults, recording, reports."""

from sim_plant.accel import install_finder

# compiled copies of the per-tick modules, where they match their source (sim_plant.accel)
install_finder()
