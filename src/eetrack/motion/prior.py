"""The PCA joint-position motion prior of the paper (section 3.1, eqs. 6-8) and its state model.

The pose is tracked as ``x = (r, o, y~)``: the root position ``r`` (the pelvis, metres), the root
orientation ``o = (roll, pitch, yaw)`` (radians, ``R_root = Rz(yaw) Ry(pitch) Rx(roll)``) and ``K``
PCA coordinates ``y~`` of the joint positions in the root's frame
(:mod:`eetrack.geometry.kinematics`)::

    y = R_root^T (joints - r),  flattened to 45 numbers;     y = y_mean + W y~      (section 3.1)

with ``W`` of shape (45, K) the first K principal components of the training frames, which are
first retargeted to the subject's body. The dynamics factorise (eqs. 6-7) into three first-order
Gaussian auto-regressions (eq. 8)::

    r_t ~ N(r_{t-1}, Sigma_r),   o_t ~ N(o_{t-1}, Sigma_o),   y~_t ~ N(y~_{t-1}, Sigma_y)

with covariances learned from the frame-to-frame differences of the training clips (never across
two clips). Because the model has zero-mean increments, each covariance is the second moment of the
differences about zero, ``sum(d d^T) / n``: a steady drift (walking forward, turning) is part of
the spread the particles must cover, not subtracted as a mean.

``Sigma_r`` is expressed in the *heading frame* of the previous frame (world axes turned about Z
by the root's yaw: x forward, y left, z up), ``r_t ~ N(r_{t-1}, Rz(yaw_{t-1}) Sigma_r
Rz(yaw_{t-1})^T)``. In world axes the displacement covariance would encode the direction the
training subjects happened to walk in (all the shared CMU walks go along world y); in the heading
frame it says "mostly forward", whatever the tracked subject's direction.

Frame rates: the covariances are learned at the prior's ``fps``. For a motion at a given speed the
displacement between frames is proportional to the frame interval, so at a sequence rate ``f`` the
covariances are multiplied by ``(fps / f)^2`` (the convention of :class:`eetrack.motion.
RandomWalk`; a diffusion would scale them by ``fps / f`` instead).

The state model :class:`PCAPoseModel` adds two safeguards to eq. (8): every standard deviation is
at least :data:`STD_FLOOR_FRACTION` of its block's RMS standard deviation and at least a small
absolute rate (:data:`MIN_STD_PER_S`), so a dimension that barely moved in training cannot freeze;
and ``y~`` is kept within ``+-CLIP_SIGMA`` (3.5) standard deviations of the training coefficients,
where 99.95 % of a Gaussian's mass lies, so the particles stay near poses the training data
contains.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import block_diag

from eetrack.geometry.body import JOINT_NAMES, BodyShape, root_rotation
from eetrack.geometry.kinematics import impose_lengths, retarget, root_frame, rpy_from_rotation
from eetrack.io.npzfile import read_npz, write_npz
from eetrack.linalg import (
    MIN_ANGLE_STD_RAD_PER_S,
    MIN_POSITION_STD_M_PER_S,
    floor_std,
    principal_components,
    psd_sqrt,
)
from eetrack.mocap.joints import resample
from eetrack.motion.limb_dynamics import fit_limb_dynamics
from eetrack.shapes import check_shape

__all__ = [
    "CLIP_SIGMA",
    "MIN_STD_PER_S",
    "STD_FLOOR_FRACTION",
    "MotionPrior",
    "PCAPoseModel",
    "PriorError",
    "fit_prior",
    "load_prior",
    "save_prior",
    "to_root_frame",
]

FORMAT = "eetrack-motion-prior"
FORMAT_VERSION = 1
N_Y = 3 * len(JOINT_NAMES)
#: ``y~`` is clipped to this many training standard deviations around 0.
CLIP_SIGMA = 3.5
#: Each standard deviation of the dynamics is at least this fraction of its block's RMS one.
STD_FLOOR_FRACTION = 0.2
#: Absolute minimum standard deviations per second of motion (divided by the sequence fps), the
#: floors of :mod:`eetrack.linalg`: r and y~ (metres of joint motion) as positions, o as angles.
MIN_STD_PER_S = {"r": MIN_POSITION_STD_M_PER_S, "o": MIN_ANGLE_STD_RAD_PER_S,
                 "y": MIN_POSITION_STD_M_PER_S}
_ARRAYS = ("mean", "components", "explained_variance_ratio", "coefficient_std", "sigma_r",
           "sigma_o", "sigma_y")
_LIMB_PREFIX = "limb_dynamics__"


class PriorError(ValueError):
    """A motion prior file that cannot be used; the message names the file and the problem."""


@dataclass(frozen=True, eq=False)
class MotionPrior:
    """A PCA joint-position prior with the Gaussian dynamics of eq. (8).

    Attributes
    ----------
    mean : ndarray of shape (45,)
        ``y_mean``: mean joint positions in the root frame (metres), joint-major.
    components : ndarray of shape (45, K)
        ``W``: orthonormal principal components, by decreasing variance.
    explained_variance_ratio : ndarray of shape (K,)
        Fraction of the training variance each component explains.
    coefficient_std : ndarray of shape (K,)
        Standard deviation of the training coefficients ``y~`` (metres).
    sigma_r : ndarray of shape (3, 3)
        Covariance of the frame-to-frame root displacement at ``fps`` (m^2), in the heading
        frame of the previous frame (module docstring).
    sigma_o : ndarray of shape (3, 3)
        Covariance of the frame-to-frame change of (roll, pitch, yaw) at ``fps`` (rad^2).
    sigma_y : ndarray of shape (K, K)
        Covariance of the frame-to-frame change of ``y~`` at ``fps`` (m^2).
    fps : float
        Frame rate the covariances were learned at.
    joint_names : tuple of str
        :data:`eetrack.geometry.body.JOINT_NAMES`.
    sources : tuple of str
        The training files.
    body_lengths : dict of str to float
        Segment lengths (metres) of the body the training motion was retargeted to.
    n_frames : int
        Number of training frames.
    limb_dynamics : dict of str to ndarray
        Learned dynamics of the end-effectors (eq. 9), empty when not learned.
    """

    mean: np.ndarray
    components: np.ndarray
    explained_variance_ratio: np.ndarray
    coefficient_std: np.ndarray
    sigma_r: np.ndarray
    sigma_o: np.ndarray
    sigma_y: np.ndarray
    fps: float
    joint_names: tuple[str, ...] = JOINT_NAMES
    sources: tuple[str, ...] = ()
    body_lengths: dict[str, float] = field(default_factory=dict)
    n_frames: int = 0
    limb_dynamics: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self):
        W = np.asarray(self.components, dtype=np.float64)
        if W.ndim != 2 or W.shape[0] != N_Y or not 1 <= W.shape[1] <= N_Y:
            raise ValueError(f"components must have shape (45, K), got {W.shape}")
        K = W.shape[1]
        expected = {"mean": (N_Y,), "components": (N_Y, K), "explained_variance_ratio": (K,),
                    "coefficient_std": (K,), "sigma_r": (3, 3), "sigma_o": (3, 3),
                    "sigma_y": (K, K)}
        for name, shape in expected.items():
            value = np.array(getattr(self, name), dtype=np.float64)
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ValueError(f"{name} must be finite with shape {shape}, got "
                                 f"{value.shape}")
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be positive, got {self.fps}")
        if tuple(self.joint_names) != JOINT_NAMES:
            raise ValueError(f"joint_names must be {list(JOINT_NAMES)}, got "
                             f"{list(self.joint_names)}")
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "joint_names", JOINT_NAMES)
        object.__setattr__(self, "sources", tuple(str(s) for s in self.sources))

    @property
    def K(self) -> int:
        """Number of principal components."""
        return self.components.shape[1]

    @property
    def explained_variance_total(self) -> float:
        """Fraction of the training variance the K components explain together."""
        return float(self.explained_variance_ratio.sum())

    def encode(self, joints_local: np.ndarray) -> np.ndarray:
        """PCA coordinates of joints in the root frame, ``y~ = W^T (y - y_mean)``.

        Parameters
        ----------
        joints_local : ndarray of shape (T, 15, 3)
            Joint positions in the root frame (:func:`to_root_frame`), metres.

        Returns
        -------
        ndarray of shape (T, K)
        """
        joints_local = np.asarray(joints_local, dtype=np.float64)
        y = joints_local.reshape(*joints_local.shape[:-2], N_Y)
        return (y - self.mean) @ self.components

    def decode(self, coefficients: np.ndarray) -> np.ndarray:
        """Joints in the root frame from PCA coordinates, ``y = y_mean + W y~``.

        Parameters
        ----------
        coefficients : ndarray of shape (T, K)

        Returns
        -------
        ndarray of shape (T, 15, 3)
            Metres, root frame.
        """
        y = self.mean + np.asarray(coefficients, dtype=np.float64) @ self.components.T
        return y.reshape(*y.shape[:-1], len(JOINT_NAMES), 3)

    def covariances(self, fps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(Sigma_r, Sigma_o, Sigma_y)`` of eq. (8) at another frame rate.

        A displacement at constant speed scales with the frame interval, so the covariances scale
        with ``(self.fps / fps)^2``.

        Parameters
        ----------
        fps : float

        Returns
        -------
        sigma_r : ndarray of shape (3, 3)
        sigma_o : ndarray of shape (3, 3)
        sigma_y : ndarray of shape (K, K)
        """
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be positive, got {fps}")
        s = (self.fps / fps) ** 2
        return s * self.sigma_r, s * self.sigma_o, s * self.sigma_y

    def state_model(self, shape: BodyShape, fps: float) -> PCAPoseModel:
        """The pose state model in ``(r, o, y~)`` for a subject and a sequence frame rate."""
        return PCAPoseModel(self, shape, fps)


def to_root_frame(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Root position, orientation and joints in the root frame.

    Parameters
    ----------
    joints : ndarray of shape (T, 15, 3)
        World joint positions of consecutive frames, metres.

    Returns
    -------
    r : ndarray of shape (T, 3)
        The pelvis.
    o : ndarray of shape (T, 3)
        (roll, pitch, yaw) of the root, radians, yaw unwrapped over the frames.
    joints_local : ndarray of shape (T, 15, 3)
        ``R_root^T (joints - r)``.
    """
    r, R = root_frame(joints)
    local = (np.asarray(joints, dtype=np.float64) - r[:, None]) @ R  # row-vector form of R^T v
    return r, rpy_from_rotation(R), local


def _second_moment(increments: list[np.ndarray]) -> np.ndarray:
    """``sum(d d^T) / n`` over the rows of all increment arrays (each of shape (T_i, d))."""
    d = np.concatenate(increments)
    return d.T @ d / d.shape[0]


def _heading_increments(r: np.ndarray, o: np.ndarray) -> np.ndarray:
    """Root displacements ``Rz(yaw_{t-1})^T (r_t - r_{t-1})``, (T, 3) and (T, 3) -> (T - 1, 3)."""
    d = np.diff(r, axis=0)
    c, s = np.cos(o[:-1, 2]), np.sin(o[:-1, 2])
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], axis=-1)


def _checked_clips(clips, fps: float | None) -> tuple[list[np.ndarray], float]:
    if len(clips) == 0:
        raise ValueError("fit_prior needs at least one clip")
    arrays, rates = [], []
    for i, (joints, clip_fps) in enumerate(clips):
        joints = np.asarray(joints, dtype=np.float64)
        check_shape(joints, ("T", 15, 3), "joints", where=f"clip {i}", finite=True)
        if not (np.isfinite(clip_fps) and clip_fps > 0):
            raise ValueError(f"clip {i}: fps must be positive, got {clip_fps}")
        arrays.append(joints)
        rates.append(float(clip_fps))
    if fps is None:
        if len(set(rates)) > 1:
            raise ValueError(f"clips have different frame rates {sorted(set(rates))}: pass fps")
        fps = rates[0]
    arrays = [a if f == fps else resample(a, f, fps) for a, f in zip(arrays, rates, strict=True)]
    short = [i for i, a in enumerate(arrays) if a.shape[0] < 2]
    if short:
        raise ValueError(f"clips {short} have fewer than 2 frames at {fps:g} fps")
    return arrays, float(fps)


def fit_prior(clips, shape: BodyShape, components: int = 6, fps: float | None = None,
              sources=()) -> MotionPrior:
    """Learn the PCA prior and the dynamics of eq. (8) from training clips.

    Every clip is resampled to ``fps``, retargeted to ``shape`` (:func:`eetrack.geometry.kinematics.
    retarget`) and expressed as ``(r, o, y)``; the PCA runs on all frames together and the
    covariances on the differences of consecutive frames within each clip.

    Parameters
    ----------
    clips : sequence of (ndarray of shape (T, 15, 3), float)
        World joint positions (metres, Z up) and frame rate of each clip.
    shape : BodyShape
        The body of the subject to be tracked.
    components : int
        K, the number of principal components.
    fps : float, optional
        Frame rate of the prior; by default the clips' (which must then agree).
    sources : sequence of str
        Names of the training files, kept as metadata.

    Returns
    -------
    MotionPrior
    """
    arrays, fps = _checked_clips(clips, fps)
    retargeted = [retarget(a, shape) for a in arrays]
    parts = [to_root_frame(a) for a in retargeted]
    Y = np.concatenate([local.reshape(-1, N_Y) for _, _, local in parts])
    n = Y.shape[0]
    if not 1 <= components <= min(N_Y, n - 1):
        raise ValueError(f"components must be in 1..{min(N_Y, n - 1)} for {n} training frames, "
                         f"got {components}")
    mean, W, variance = principal_components(Y)  # eq. (6)
    if variance.sum() <= 0:
        raise ValueError("the training frames are all identical: no variance to model")
    W = W[:, :components]
    coefficients = [(local.reshape(-1, N_Y) - mean) @ W for _, _, local in parts]
    return MotionPrior(
        mean=mean,
        components=W,
        explained_variance_ratio=variance[:components] / variance.sum(),
        coefficient_std=np.sqrt(variance[:components]),
        sigma_r=_second_moment([_heading_increments(r, o) for r, o, _ in parts]),  # eq. (8)
        sigma_o=_second_moment([np.diff(o, axis=0) for _, o, _ in parts]),  # eq. (8)
        sigma_y=_second_moment([np.diff(c, axis=0) for c in coefficients]),  # eq. (8)
        fps=fps,
        sources=tuple(sources),
        body_lengths=dict(shape.lengths),
        n_frames=n,
        limb_dynamics=fit_limb_dynamics(retargeted, fps),  # eq. (9)
    )


# ------------------------------------------------------------------------------ state model
def _std_floor(sigma: np.ndarray, minimum: float) -> float:
    """The least standard deviation of a block: ``max(minimum, STD_FLOOR_FRACTION * RMS std)``."""
    return max(minimum, STD_FLOOR_FRACTION * float(np.sqrt(np.mean(np.clip(np.diag(sigma), 0.0,
                                                                            None)))))




class PCAPoseModel:
    """Pose state model in ``x = (r, o, y~)``, ``D = 6 + K`` (module docstring).

    Offers the methods of every pose state model (:class:`eetrack.motion.random_walk.RandomWalk`):
    :meth:`initial_state`, :meth:`joints`, :meth:`propagate`.

    Parameters
    ----------
    prior : MotionPrior
    shape : BodyShape
        The tracked subject's body: the decoded joints get its segment lengths.
    fps : float
        Frame rate of the sequence.

    Attributes
    ----------
    sigma : ndarray of shape (D, D)
        Block-diagonal ``(Sigma_r, Sigma_o, Sigma_y)`` of eq. (8) at ``fps``, with the floors;
        the ``r`` block is in the heading frame (for a state of yaw 0 it is the world's).
    lower, upper : ndarray of shape (K,)
        The box ``+-CLIP_SIGMA`` training standard deviations that bounds ``y~``.
    """

    def __init__(self, prior: MotionPrior, shape: BodyShape, fps: float):
        self.prior = prior
        self.shape = shape
        blocks = prior.covariances(fps)
        self.sigma = block_diag(*(floor_std(S, _std_floor(S, MIN_STD_PER_S[key] / fps))
                                  for S, key in zip(blocks, "roy", strict=True)))
        self._sqrt = psd_sqrt(self.sigma)
        self.upper = CLIP_SIGMA * prior.coefficient_std
        self.lower = -self.upper

    @property
    def D(self) -> int:
        """State dimension, 6 + K."""
        return 6 + self.prior.K

    def initial_state(self, joints: np.ndarray) -> np.ndarray:
        """The state of 15 joints: (pelvis, root roll/pitch/yaw, PCA coordinates).

        Parameters
        ----------
        joints : ndarray of shape (15, 3)

        Returns
        -------
        ndarray of shape (D,)
        """
        r, o, local = to_root_frame(np.asarray(joints, dtype=np.float64)[None])
        return np.concatenate([r[0], o[0], self.prior.encode(local)[0]])

    def joints(self, states: np.ndarray) -> np.ndarray:
        """Joint positions ``R(o) decode(y~) + r`` with the body's segment lengths imposed.

        Parameters
        ----------
        states : ndarray of shape (P, D)

        Returns
        -------
        ndarray of shape (P, 15, 3)
        """
        states = np.asarray(states, dtype=np.float64)
        local = self.prior.decode(states[:, 6:])
        world = local @ np.swapaxes(root_rotation(states[:, 3:6]), 1, 2) + states[:, None, :3]
        return impose_lengths(world, self.shape)

    def propagate(self, states: np.ndarray, scale: float, rng: np.random.Generator
                  ) -> np.ndarray:
        """Sample ``x_t ~ N(x_{t-1}, scale^2 Sigma)`` (eqs. 7-8) and bound ``y~``.

        The root displacement is drawn in the heading frame and turned by each state's yaw.
        ``y~`` is clipped to the box ``[lower, upper]``, widened to contain each input state, so
        the noise never pushes a particle further outside the box and never moves it by more
        than the noise.

        Parameters
        ----------
        states : ndarray of shape (P, D)
        scale : float
            Multiplies the standard deviations (annealing layers shrink it).
        rng : numpy.random.Generator

        Returns
        -------
        ndarray of shape (P, D)
        """
        states = np.asarray(states, dtype=np.float64)
        noise = scale * rng.standard_normal(states.shape) @ self._sqrt
        c, s = np.cos(states[:, 5]), np.sin(states[:, 5])
        dx, dy = noise[:, 0], noise[:, 1]
        noise[:, :2] = np.stack([c * dx - s * dy, s * dx + c * dy], axis=-1)
        out = states + noise
        y, y0 = out[:, 6:], states[:, 6:]
        out[:, 6:] = np.clip(y, np.minimum(self.lower, y0), np.maximum(self.upper, y0))
        return out


# ------------------------------------------------------------------------------------ files
def save_prior(prior: MotionPrior, path) -> None:
    """Write a prior as one ``.npz``: its arrays and a JSON ``metadata`` string.

    Parameters
    ----------
    prior : MotionPrior
    path : str or Path
        Written as given (no suffix is added).
    """
    metadata = {
        "format": FORMAT, "version": FORMAT_VERSION, "fps": prior.fps, "K": prior.K,
        "joint_names": list(prior.joint_names), "sources": list(prior.sources),
        "body_lengths": prior.body_lengths, "n_frames": prior.n_frames,
        "explained_variance_ratio": prior.explained_variance_ratio.tolist(),
        "explained_variance_total": prior.explained_variance_total,
    }
    arrays = {name: getattr(prior, name) for name in _ARRAYS}
    arrays.update({_LIMB_PREFIX + k: np.asarray(v) for k, v in prior.limb_dynamics.items()})
    write_npz(path, metadata, arrays)


def load_prior(path) -> MotionPrior:
    """Read a prior written by :func:`save_prior`.

    Raises
    ------
    PriorError
        If the file is missing, not an ``.npz``, or lacks or has malformed arrays or metadata.
    """
    meta, arrays = read_npz(path, PriorError, "motion prior")
    missing = [k for k in _ARRAYS if k not in arrays]
    if missing:
        raise PriorError(f"{path}: not a motion prior: missing {', '.join(missing)}")
    try:
        if meta.get("format") != FORMAT:
            raise ValueError(f"format is not {FORMAT!r}")
        if meta.get("version") != FORMAT_VERSION:
            raise ValueError(f"unsupported version {meta.get('version')!r}")
        prior = MotionPrior(
            **{k: arrays[k] for k in _ARRAYS}, fps=float(meta["fps"]),
            joint_names=tuple(meta["joint_names"]), sources=tuple(meta["sources"]),
            body_lengths={str(k): float(v) for k, v in meta["body_lengths"].items()},
            n_frames=int(meta["n_frames"]),
            limb_dynamics={k[len(_LIMB_PREFIX):]: v for k, v in arrays.items()
                           if k.startswith(_LIMB_PREFIX)})
        if prior.K != meta["K"]:
            raise ValueError(f"metadata says K = {meta['K']} but the components have "
                             f"{prior.K} columns")
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise PriorError(f"{path}: malformed motion prior: {err!r}") from None
    return prior
