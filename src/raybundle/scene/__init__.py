"""The scene: the plain data that flows between raybundle's stages.

Keypoints of an image, feature tracks across images, observations and bundle-adjustment problems, and the sparse
reconstruction (cameras, images with poses, 3D points with tracks). This layer depends only on ``camera`` (the
intrinsic ``Camera`` and its models) and ``geometry`` (poses, rotations); everything above builds on it.
"""

from raybundle.scene.bundle_problem import BundleProblem, Observations
from raybundle.scene.keypoints import Keypoints
from raybundle.scene.reconstruction import BundleIndex, Image, ObservationTable, Point3D, Reconstruction
from raybundle.scene.tracks import Tracks

__all__ = [
    "BundleIndex",
    "BundleProblem",
    "Image",
    "Keypoints",
    "ObservationTable",
    "Observations",
    "Point3D",
    "Reconstruction",
    "Tracks",
]
