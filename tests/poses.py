"""Poses for tests: a standing subject with some joint angles set; random walks."""

import numpy as np

from eetrack.geometry.body import DOF_INDEX, N_DOF, forward_kinematics, pose_limits
from eetrack.synthetic.gait import GaitParameters, walking_poses


def make_pose(**angles_deg) -> np.ndarray:
    """The zero pose standing at pelvis height 0.95 m, with the named angles in degrees.

    Returns
    -------
    ndarray of shape (36,)
    """
    pose = np.zeros(N_DOF)
    pose[2] = 0.95
    for name, value in angles_deg.items():
        pose[DOF_INDEX[name]] = np.deg2rad(value)
    return pose


def random_poses(rng, n):
    """Poses with every joint angle uniform in its limits and a random heading."""
    lo, hi = pose_limits()
    pose = rng.uniform(np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi),
                       size=(n, len(lo)))
    pose[:, :3] = rng.normal(0, 1, (n, 3)) + np.array([0, 0, 1])
    return pose


def random_walks(n_people: int, n_frames: int, seed: int) -> list[np.ndarray]:
    """Joints (n_frames + 40, 15, 3) of ``n_people`` procedural walks of random gaits."""
    rng = np.random.default_rng(seed)
    walks = []
    for _ in range(n_people):
        poses, shape = walking_poses(GaitParameters.random(rng), n_frames + 40, 60.0, rng)
        walks.append(forward_kinematics(poses, shape))
    return walks
