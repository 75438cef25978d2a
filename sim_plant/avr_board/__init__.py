"""The brake board's real firmware image in the loop: simavr runner, its wrapper, the servo."""

from sim_plant.avr_board.board import IMAGE, RUNNER, AvrBoard, AvrBoardError, PtyAvrBoard, check_image, missing_runner
from sim_plant.avr_board.servo import ServoModel

__all__ = ["AvrBoard", "AvrBoardError", "IMAGE", "PtyAvrBoard", "RUNNER", "ServoModel", "check_image", "missing_runner"]
