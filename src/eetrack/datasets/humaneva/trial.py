"""One HumanEva-I trial, opened: its files, cameras, synchronisation, mocap and measurements.

:meth:`HumanEvaTrial.open` reads everything a trial needs (the other modules of
:mod:`eetrack.datasets.humaneva`); the trial then gives the ground truth
(:meth:`HumanEvaTrial.groundtruth`, metres) and the video frames (:meth:`HumanEvaTrial.images`) at
synced frames, and the actor's cone radii (:meth:`HumanEvaTrial.body_radii`).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

from eetrack.datasets.humaneva.joints import joints_from_endpoints
from eetrack.datasets.humaneva.layout import HumanEvaError, TrialFiles, locate, read_camera
from eetrack.datasets.humaneva.measurements import (
    body_radii_m,
    lookup_measurement,
    read_measurements,
    torso_radius_m,
)
from eetrack.datasets.humaneva.mocap import Mocap, read_mocap
from eetrack.datasets.humaneva.pose import pose_endpoints
from eetrack.datasets.humaneva.sync import Synchronisation, read_ofs, synchronise
from eetrack.datasets.humaneva.video import read_video, video_frame_count
from eetrack.geometry.cameras import Camera

__all__ = ["HumanEvaTrial"]


class HumanEvaTrial:
    """One trial of HumanEva-I, opened with :meth:`HumanEvaTrial.open`.

    Attributes
    ----------
    files : TrialFiles
    cameras : list of Camera
        The requested cameras, metres.
    mocap : Mocap
        The dynamic trial.
    measurements : dict of str to float
        The actor's ``.mp`` (mm).
    torso_radius : float
        ``r`` in metres, from ``Static.mat`` (official) or, without it, from the dynamic trial.
    sync : Synchronisation or None
        None when the trial has no ``.ofs`` file.
    """

    def __init__(self, files: TrialFiles, cameras: list[Camera], mocap: Mocap,
                 static: Mocap | None, measurements: dict[str, float],
                 sync: Synchronisation | None):
        self.files, self.cameras, self.mocap = files, cameras, mocap
        self.measurements, self.sync = measurements, sync
        self._shape_mocap = mocap if static is None else static
        self.torso_radius = torso_radius_m(self._shape_mocap, skip_missing=static is None)

    @classmethod
    def open(cls, root, subject: str, action: str, trial: int,
             cameras: Sequence[str] = ("C1", "C2", "C3")) -> HumanEvaTrial:
        """Locate and read a trial's calibration, synchronisation, mocap and measurements.

        Parameters
        ----------
        root : str or Path
        subject, action : str
        trial : int
        cameras : sequence of str
            May be empty to read the mocap only.

        Returns
        -------
        HumanEvaTrial
        """
        files = locate(root, subject, action, trial, cameras)
        offsets = {c: read_ofs(p) for c, p in files.sync.items()}
        static = read_mocap(files.static) if files.static is not None else None
        return cls(files, [read_camera(files.calibration[c], c) for c in files.cameras],
                   read_mocap(files.mocap), static, read_measurements(files.measurements),
                   synchronise(offsets) if offsets else None)

    @property
    def shoulder_offsets_m(self) -> tuple[float, float]:
        """Left and right ``ShoulderOffset`` of the ``.mp``, metres."""
        return (lookup_measurement(self.measurements, "LShoulderOffset") / 1000.0,
                lookup_measurement(self.measurements, "RShoulderOffset") / 1000.0)

    def _require_sync(self) -> Synchronisation:
        if self.sync is None:
            raise HumanEvaError(f"{self.files.mocap}: no .ofs sync file for this trial")
        return self.sync

    def last_frame(self) -> int:
        """The last synced frame with mocap and every requested camera's video."""
        return self._require_sync().last_frame(
            self.mocap.n_rows, {c: video_frame_count(p) for c, p in self.files.videos.items()})

    def pose_at(self, t) -> tuple[np.ndarray, np.ndarray]:
        """End points at fractional 1-based mocap rows.

        See :func:`eetrack.datasets.humaneva.pose.pose_endpoints`.

        Returns
        -------
        endpoints : ndarray of shape (T, 20, 3)
        valid : ndarray of shape (T,) of bool
        """
        return pose_endpoints(self.mocap, t, self.torso_radius, self.shoulder_offsets_m)

    def groundtruth(self, frames) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ground truth at synced frames.

        Parameters
        ----------
        frames : ndarray of shape (T,) of int
            Synced frame numbers ``k`` (1-based).

        Returns
        -------
        endpoints : ndarray of shape (T, 20, 3)
        joints : ndarray of shape (T, 15, 3)
            Metres, :data:`eetrack.geometry.body.JOINT_NAMES` order.
        valid : ndarray of shape (T,) of bool
        """
        endpoints, valid = self.pose_at(self._require_sync().mocap_time(frames))
        return endpoints, joints_from_endpoints(endpoints), valid

    def images(self, frames) -> Iterator[list[np.ndarray]]:
        """The requested cameras' video frames at increasing synced frames.

        Yields
        ------
        list of ndarray of shape (480, 640, 3), uint8, BGR
            One image per camera, in camera order.
        """
        sync = self._require_sync()
        streams = [read_video(self.files.videos[c], sync.video_index(c, frames))
                   for c in self.files.cameras]
        yield from (list(views) for views in zip(*streams, strict=True))

    def body_radii(self) -> dict[str, tuple[float, float]]:
        """The actor's cone radii (:func:`eetrack.datasets.humaneva.measurements.body_radii_m`)."""
        return body_radii_m(self._shape_mocap, self.measurements, self.torso_radius)
