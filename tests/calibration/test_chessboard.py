"""Chessboard detection on a rendered board with known corners; board_points order; bad input."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from raybundle.calibration.chessboard import ChessboardOptions, board_points, detect_chessboard
from raybundle.geometry.homography import apply_homography

SQUARE_PX = 40


def _rendered_board(H: np.ndarray, size=(640, 480)):
    """A 10×7-square board (9×6 inner corners) warped by H into an image; the true inner corners (54, 2)."""
    margin = SQUARE_PX
    board = np.full((7 * SQUARE_PX + 2 * margin, 10 * SQUARE_PX + 2 * margin), 255, np.uint8)
    for r in range(7):
        for c in range(10):
            if (r + c) % 2 == 0:
                y0, x0 = margin + r * SQUARE_PX, margin + c * SQUARE_PX
                board[y0:y0 + SQUARE_PX, x0:x0 + SQUARE_PX] = 0
    # Square edges lie between pixels: pixel centres are at integers, so an edge at column k is at x = k - 0.5.
    c, r = np.meshgrid(np.arange(1, 10), np.arange(1, 7))
    inner = np.column_stack([margin + c.ravel() * SQUARE_PX - 0.5, margin + r.ravel() * SQUARE_PX - 0.5])
    image = cv2.warpPerspective(board, H, size, flags=cv2.INTER_LINEAR, borderValue=255)
    return cv2.GaussianBlur(image, (0, 0), 0.8), apply_homography(H, inner)


H_TILTED = np.array([[0.9, 0.12, 60.0], [-0.05, 0.85, 70.0], [1.5e-4, 2e-4, 1.0]])


def test_board_points_order_and_shape():
    pts = board_points((9, 6), 0.025)
    assert pts.shape == (54, 3) and pts.dtype == np.float64
    np.testing.assert_allclose(pts[1], [0.025, 0, 0])  # along a row first
    np.testing.assert_allclose(pts[9], [0, 0.025, 0])  # then the next row
    np.testing.assert_allclose(pts[-1], [8 * 0.025, 5 * 0.025, 0])
    assert np.all(pts[:, 2] == 0)


@pytest.mark.parametrize("options", [ChessboardOptions(), ChessboardOptions(use_sector_based=False)],
                         ids=["sector_based", "classic"])
def test_detects_rendered_board(options):
    image, truth = _rendered_board(H_TILTED)
    corners = detect_chessboard(image, (9, 6), options)
    assert corners is not None and corners.shape == (54, 2) and corners.dtype == np.float64
    # OpenCV may start from either end of the board (a 180° turn of the grid); compare in the matching order.
    if np.linalg.norm(corners[0] - truth[0]) > np.linalg.norm(corners[0] - truth[-1]):
        corners = corners[::-1]
    err = np.linalg.norm(corners - truth, axis=1)
    assert err.max() < 0.3, err.max()


def test_no_board_gives_none():
    rng = np.random.default_rng(0)
    assert detect_chessboard(rng.integers(0, 255, (240, 320), dtype=np.uint8), (9, 6)) is None
    image, _ = _rendered_board(H_TILTED)
    assert detect_chessboard(image, (8, 8)) is None  # the wrong pattern is not found


def test_bad_input():
    image, _ = _rendered_board(H_TILTED)
    with pytest.raises(ValueError, match="uint8"):
        detect_chessboard(image.astype(np.float32), (9, 6))
    with pytest.raises(ValueError, match="shape"):
        detect_chessboard(np.dstack([image] * 3), (9, 6))
    with pytest.raises(ValueError, match="pattern"):
        detect_chessboard(image, (9,))
    with pytest.raises(ValueError, match="pattern"):
        board_points((1, 6))
    with pytest.raises(ValueError, match="square"):
        board_points((9, 6), -1.0)
    with pytest.raises(ValueError, match="detector"):
        detect_chessboard(image, (9, 6), ChessboardOptions(use_sector_based=False, fallback=False))
    with pytest.raises(ValueError, match="subpix_window"):
        ChessboardOptions(subpix_window=0).check()
