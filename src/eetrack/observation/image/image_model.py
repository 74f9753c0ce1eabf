"""The image observation model of one frame, P(z | x): eq. (4), the silhouette term, eq. (3).

:class:`ImageObservation` fixes everything that depends on the frame and the predicted pose (the
image edge points of eq. 4's second term, the foreground points of the silhouette term), then
evaluates any number of poses given as joint positions, counting particle x camera evaluations.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from eetrack.geometry.body import BodyShape
from eetrack.geometry.projection import ContourTemplate, contour_points, project_parts
from eetrack.observation.image.chamfer import (
    ChamferConfig,
    chamfer_errors,
    log_likelihood,
    select_edge_points,
)
from eetrack.observation.image.features import FrameFeatures
from eetrack.observation.image.point_grid import PointGrid, point_grid
from eetrack.observation.image.silhouette import (
    GRID_CELL_PX,
    InteriorTemplate,
    SilhouetteConfig,
    interior_points,
    silhouette_errors,
)

__all__ = ["ImageObservation"]


@dataclass
class ImageObservation:
    """log P(z | x) of one frame for poses given by their joints.

    Build it with :meth:`for_frame`; call it with joints of shape (P, 15, 3).

    Attributes
    ----------
    evaluations : int
        Particle x camera evaluations so far.
    """

    cameras: list
    shape: BodyShape
    template: ContourTemplate
    features: FrameFeatures
    edge_points: list
    chamfer: ChamferConfig
    max_distance_px: float
    silhouette: tuple | None = None  # (weight_px, InteriorTemplate, PointGrid of foreground points)
    evaluations: int = field(default=0)

    @classmethod
    def for_frame(cls, cameras, shape: BodyShape, template: ContourTemplate,
                  interior: InteriorTemplate, features: FrameFeatures,
                  predicted_joints: np.ndarray, chamfer: ChamferConfig,
                  silhouette: SilhouetteConfig, max_distance_px: float) -> ImageObservation:
        """The observation of a frame, with its point sets chosen near a predicted pose.

        Parameters
        ----------
        predicted_joints : ndarray of shape (15, 3)
            Usually the previous frame's estimate.
        silhouette : SilhouetteConfig
            Used when the features carry a foreground mask and its weight is positive.
        """
        predicted = project_parts(predicted_joints[None], shape.radii_array(), cameras)
        xy, visible = contour_points(predicted, template)
        contour = [xy[0, c][visible[0, c]] for c in range(len(cameras))]
        edge_points = [select_edge_points(features.outline[c], contour[c], chamfer.band_px,
                                          chamfer.edge_points) for c in range(len(cameras))]
        sil = None
        if features.foreground is not None and silhouette.weight_px > 0:
            inner = interior_points(predicted, interior)
            sil = (silhouette.weight_px, interior, point_grid([select_edge_points(
                features.foreground[c], np.concatenate([contour[c], inner[0, c]]),
                silhouette.band_px, silhouette.foreground_points) for c in range(len(cameras))],
                GRID_CELL_PX))
        return cls(list(cameras), shape, template, features, edge_points, chamfer,
                   max_distance_px, sil)

    @cached_property
    def edge_grid(self) -> PointGrid:
        """:attr:`edge_points` bucketed once for all the particle sets of the frame."""
        return point_grid(self.edge_points, self.chamfer.edge_max_distance_px)

    def errors(self, joints: np.ndarray) -> np.ndarray:
        """Eps of every pose in every camera (eq. 4 plus the weighted silhouette term).

        Parameters
        ----------
        joints : ndarray of shape (P, 15, 3)

        Returns
        -------
        ndarray of shape (P, C)
        """
        radii = self.shape.radii_array()
        if self.chamfer.backend == "cuda":  # imported here: numba.cuda takes a second
            from eetrack.observation.image.cuda_backend import (
                chamfer_errors_cuda as chamfer,
            )
            from eetrack.observation.image.cuda_backend import (
                silhouette_errors_cuda as silhouette,
            )
            poses = (joints, radii, self.cameras)  # projected on the GPU
        else:
            chamfer, silhouette = chamfer_errors, silhouette_errors
            poses = (project_parts(joints, radii, self.cameras),)
        if self.chamfer.weight > 0:
            eps = self.chamfer.weight * chamfer(
                *poses, self.template, self.features.distance, self.edge_grid,
                self.max_distance_px, self.chamfer.edge_max_distance_px)
        else:
            eps = np.zeros((len(joints), len(self.cameras)))
        if self.silhouette is not None:
            weight, interior, fg_points = self.silhouette
            eps += weight * silhouette(*poses, interior, self.features.foreground, fg_points)
        self.evaluations += eps.size
        return eps

    def __call__(self, joints: np.ndarray) -> np.ndarray:
        """Log P(z | x) of eq. (3) for joints of shape (P, 15, 3) -> (P,)."""
        return log_likelihood(self.errors(joints), self.chamfer.sigma_z_px)
