"""Motion capture: OptiTrack Motive exports read as the robot's pose (motive) and aligned to the controller's clock (align)."""
