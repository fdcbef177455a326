"""Chessboard corners in an image and their positions on the board, with OpenCV's detectors.

``detect_chessboard`` tries the sector-based detector first (``cv2.findChessboardCornersSB``, Duda & Frese,
"Accurate detection and localization of checkerboard corners for calibration", BMVC 2018), and falls back to the
classic quad detector (``cv2.findChessboardCorners``) refined by ``cv2.cornerSubPix`` where it fails (blur, small
boards). ``board_points`` gives the board coordinates in the order both detectors return the corners: row by row,
``pattern[0]`` corners per row.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from raybundle._validation import as_array

__all__ = ["ChessboardOptions", "board_points", "detect_chessboard"]


def _check_pattern(pattern) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in pattern)
    except (TypeError, ValueError):
        raise ValueError(f"pattern must be (columns, rows) of inner corners, got {pattern!r}") from None
    if cols < 2 or rows < 2 or (cols, rows) != tuple(pattern):
        raise ValueError(f"pattern must be two integers >= 2 (inner corners per row, per column), got {pattern!r}")
    return cols, rows


@dataclass
class ChessboardOptions:
    """How ``detect_chessboard`` looks for the board.

    use_sector_based: try ``findChessboardCornersSB`` first (True); it is more accurate and robust than the
        classic detector, which is then only the fallback.
    sb_flags: flags of the sector-based detector (default 0, none). On a rendered test board NORMALIZE_IMAGE put
        two corners 3.5 px off; EXHAUSTIVE | ACCURACY find a few more boards, at several times the cost, and a
        failed search is slow, so the fast default plus the classic fallback is preferred.
    fallback: use ``findChessboardCorners`` + ``cornerSubPix`` when the sector-based detector finds nothing.
    classic_flags: flags of the classic detector (default ADAPTIVE_THRESH | NORMALIZE_IMAGE).
    subpix_window: half size of the ``cornerSubPix`` search window in pixels (5 → an 11×11 window).
    subpix_iterations, subpix_epsilon: its stopping criteria.
    """

    use_sector_based: bool = True
    sb_flags: int = 0
    fallback: bool = True
    classic_flags: int = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    subpix_window: int = 5
    subpix_iterations: int = 30
    subpix_epsilon: float = 1e-3

    def check(self) -> None:
        """Raise ValueError for a bad option."""
        if not (self.use_sector_based or self.fallback):
            raise ValueError("at least one detector must be enabled (use_sector_based or fallback)")
        if int(self.subpix_window) != self.subpix_window or self.subpix_window < 1:
            raise ValueError(f"subpix_window must be a positive integer, got {self.subpix_window}")
        if int(self.subpix_iterations) != self.subpix_iterations or self.subpix_iterations < 1:
            raise ValueError(f"subpix_iterations must be a positive integer, got {self.subpix_iterations}")
        if not (np.isfinite(self.subpix_epsilon) and self.subpix_epsilon > 0):
            raise ValueError(f"subpix_epsilon must be positive, got {self.subpix_epsilon}")


def board_points(pattern=(9, 6), square: float = 1.0) -> np.ndarray:
    """Board coordinates (N, 3), N = columns·rows, of the inner corners of a ``pattern`` (columns, rows) board.

    Corner k = r·columns + c lies at (c·square, r·square, 0): the order in which OpenCV's detectors return them.
    ``square`` is the side of one square in the unit wanted for the poses (e.g. metres).
    """
    cols, rows = _check_pattern(pattern)
    if not (np.isfinite(square) and square > 0):
        raise ValueError(f"square must be a positive length, got {square}")
    c, r = np.meshgrid(np.arange(cols, dtype=np.float64), np.arange(rows, dtype=np.float64))
    return np.column_stack([c.ravel() * square, r.ravel() * square, np.zeros(cols * rows)])


def detect_chessboard(image, pattern=(9, 6), options: ChessboardOptions | None = None) -> np.ndarray | None:
    """Inner corners (N, 2) in pixels of a ``pattern`` (columns, rows) chessboard in ``image`` (H, W) uint8.

    Returns None when the whole board is not found. Pixel (0, 0) is the centre of the top-left pixel, as in OpenCV.
    Raises ValueError for an image that is not a 2-D uint8 array or a bad pattern.
    """
    opts = ChessboardOptions() if options is None else options
    opts.check()
    cols, rows = _check_pattern(pattern)
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise ValueError(f"image must be uint8, got {img.dtype}")
    img = as_array("image", img, (None, None), dtype=np.uint8)
    if min(img.shape) < 8:
        raise ValueError(f"image is too small for a chessboard: {img.shape}")
    img = np.ascontiguousarray(img)
    if opts.use_sector_based:
        found, corners = cv2.findChessboardCornersSB(img, (cols, rows), flags=int(opts.sb_flags))
        if found:
            return corners.reshape(-1, 2).astype(np.float64)
    if opts.fallback:
        found, corners = cv2.findChessboardCorners(img, (cols, rows), flags=int(opts.classic_flags))
        if found:
            w = int(opts.subpix_window)
            criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, int(opts.subpix_iterations),
                        float(opts.subpix_epsilon))
            corners = cv2.cornerSubPix(img, corners.astype(np.float32), (w, w), (-1, -1), criteria)
            return corners.reshape(-1, 2).astype(np.float64)
    return None
