"""Camera calibration from images of a planar chessboard: corner detection, Zhang's closed form, refinement."""

from raybundle.calibration.calibrate import CalibrationOptions, CalibrationResult, calibrate_camera
from raybundle.calibration.chessboard import ChessboardOptions, board_points, detect_chessboard
from raybundle.calibration.zhang import ZhangOptions, ZhangResult, zhang_calibration

__all__ = [
    "CalibrationOptions",
    "CalibrationResult",
    "ChessboardOptions",
    "ZhangOptions",
    "ZhangResult",
    "board_points",
    "calibrate_camera",
    "detect_chessboard",
    "zhang_calibration",
]
