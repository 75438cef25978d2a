"""Host-side implementations of the firmware ports (firmware/ports.py) and the
adapters the harness uses to stand in for real hardware."""
