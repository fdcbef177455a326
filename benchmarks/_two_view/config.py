"""The two-view benchmark's settings: scenes, budgets, method settings shared by both sides, metrics, methods."""

from __future__ import annotations

from _common import thread_env

THREADS = 2
THREAD_ENV = thread_env(THREADS)

SEED = 20240611
FOCAL = 800.0
WIDTH, HEIGHT = 640, 480
BASELINE = 1.0
DEPTH_RANGE = (4.0, 10.0)
MAX_ROLL_DEG = 25.0
NOISE_PX = 1.0
IMAGE_MARGIN_PX = 2.0  # noise-free projections lie at least this far inside the image
PNP_CENTRE_BOX = 5.0

SIZES = (1000, 5000)
OUTLIER_RATIOS = (0.1, 0.3, 0.5, 0.7)
PNP_SIZE = 1000
TRIALS = 20
QUICK_TRIALS = 2
LARGE_RATIOS = (0.3,)  # outlier ratios at which the largest N runs (time budget)
# Per-cell time budgets (seconds of the group's own calls): after a scene, a group of methods stops drawing
# scenes once its calls in this cell have taken this long and it has run MIN_TRIALS scenes. 0 = no budget.
E_BUDGET_S = 100.0
F_BUDGET_S = 25.0
PNP_BUDGET_S = 25.0
MIN_TRIALS = 5

# Method settings, the same on both sides where both have them.
EPIPOLAR_THRESHOLD_PX = 1.0  # findEssentialMat/findFundamentalMat threshold; raybundle's max_error
PNP_THRESHOLD_PX = 4.0  # solvePnPRansac reprojectionError; raybundle's max_error
CONFIDENCE = 0.999
MAX_ITERATIONS = 10000  # OpenCV maxIters / iterationsCount and raybundle's RANSAC cap

# Metrics.
AUC_THRESHOLDS = (5.0, 10.0)
SUCCESS_DEG = 5.0
PNP_SUCCESS_CENTRE = 0.5  # scene units (depths are 4–10)
EQUAL_ACCURACY_DEG = 0.1
TIME_RATIO_TARGET = 1.5
BOOTSTRAP = 2000
OTHER_LOAD_WARN = 0.10

TWO_VIEW_E = ("raybundle-E", "opencv-E", "opencv-E-MAGSAC")
TWO_VIEW_F = ("raybundle-F", "opencv-F-RANSAC", "opencv-F-MAGSAC")
PNP_METHODS = ("raybundle-PnP", "opencv-PnP-P3P", "opencv-PnP-ITERATIVE")
LABELS = {
    "raybundle-E": "raybundle estimate_essential",
    "opencv-E": "cv2.findEssentialMat (RANSAC) + recoverPose",
    "opencv-E-MAGSAC": "cv2.findEssentialMat (USAC_MAGSAC) + recoverPose [reference]",
    "raybundle-F": "raybundle estimate_fundamental",
    "opencv-F-RANSAC": "cv2.findFundamentalMat FM_RANSAC",
    "opencv-F-MAGSAC": "cv2.findFundamentalMat USAC_MAGSAC",
    "raybundle-PnP": "raybundle estimate_absolute_pose",
    "opencv-PnP-P3P": "cv2.solvePnPRansac SOLVEPNP_P3P",
    "opencv-PnP-ITERATIVE": "cv2.solvePnPRansac SOLVEPNP_ITERATIVE (default)",
}
OPENCV_PEERS = {
    "raybundle-E": ("opencv-E", "opencv-E-MAGSAC"),
    "raybundle-F": ("opencv-F-RANSAC", "opencv-F-MAGSAC"),
    "raybundle-PnP": ("opencv-PnP-P3P", "opencv-PnP-ITERATIVE"),
}

