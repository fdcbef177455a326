"""The scene: the plain data that flows between raybundle's stages.

Keypoints of an image, feature tracks across images, observations and bundle-adjustment problems, the sparse
reconstruction (cameras, images with poses, 3D points with tracks) and triangle meshes. This layer depends only on
``camera`` (the intrinsic ``Camera`` and its models) and ``geometry`` (poses, rotations); everything above builds on
it.
"""

from raybundle.scene.bundle_problem import BundleProblem, Observations
from raybundle.scene.keypoints import Keypoints
from raybundle.scene.mesh import Mesh
from raybundle.scene.reconstruction import BundleIndex, Image, ObservationTable, Point3D, Reconstruction
from raybundle.scene.tracks import Tracks
from raybundle.scene.visibility import PointVisibility

__all__ = [
    "BundleIndex",
    "BundleProblem",
    "Image",
    "Keypoints",
    "Mesh",
    "ObservationTable",
    "Observations",
    "Point3D",
    "PointVisibility",
    "Reconstruction",
    "Tracks",
]
