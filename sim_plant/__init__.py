"""The simulated robot and its devices: physics, the EPOS2 emulator, the brake board, the
emulated USB-CAN adapter, and the compiled copies of the per-tick modules."""

from sim_plant.accel import install_finder

# compiled copies of the per-tick modules, where they match their source (sim_plant.accel)
install_finder()
