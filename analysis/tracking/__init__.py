"""Motion capture: OptiTrack Motive exports read as the robot's pose (motive) and aligned
to the controller's clock on the brake engagements (align)."""
