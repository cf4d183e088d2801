"""Geometric refinement of a calibration from the stereo pair itself (beyond the paper).

- :mod:`~stereocalib.refine.stereo`: dense SGBM disparity with a left-right check.
- :mod:`~stereocalib.refine.ground`: RANSAC ground plane -> pitch, roll, height.
- :mod:`~stereocalib.refine.essential`: essential matrix -> the right camera's relative pose.
- :mod:`~stereocalib.core.fusion`: inverse-variance fusion of estimates.
- :mod:`~stereocalib.refine.refiner`: the entry point :func:`refine`.
"""

from stereocalib.core.fusion import fuse, fuse_many
from stereocalib.refine.essential import RelativePose, estimate_relative_pose, pose_from_matches
from stereocalib.refine.ground import GroundEstimate, fit_ground
from stereocalib.refine.refiner import RefineResult, disparity_proxy, refine, refine_sequence
from stereocalib.refine.stereo import compute_disparity

__all__ = [
    "GroundEstimate",
    "RefineResult",
    "RelativePose",
    "compute_disparity",
    "disparity_proxy",
    "estimate_relative_pose",
    "fit_ground",
    "fuse",
    "fuse_many",
    "pose_from_matches",
    "refine",
    "refine_sequence",
]
