"""Brake-link helpers for the plant side (the emulator itself is sim_plant/brake_emulator.py)."""
