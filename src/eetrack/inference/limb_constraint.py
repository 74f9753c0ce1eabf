r"""The end-effector loop of ``ee``: the limb filters' estimate ``g`` constrains the pose, eq. (5).

Coupling to the pose. :func:`kinematic_log_likelihood` is ``log P(g | x)`` with
``P(g | x) = N(f(x), Sigma_g)``, ``f(x)`` the limb states of the pose's joints
(:func:`eetrack.geometry.limbs.limb_states_from_joints`) and ``Sigma_g`` isotropic: ``sigma_p`` on
the proximal joint and ``sigma_dir`` on the direction, whose residual is the angle between the two
limb directions (equal to the difference of the tilt coordinates to first order, and defined for
every direction). Each limb's term is weighted by how many views see it (:func:`limb_weights`).

One frame of the loop (:class:`EndEffectorLoop`, the interleaving of the paper's Fig. 1):

1. :meth:`EndEffectorLoop.step` computes the visibilities of Fig. 4 from the last output pose,
   runs the four limb filters (:class:`eetrack.inference.endeffectors.EndEffectorTracker`) and
   returns the frame's :class:`LimbFrame`: the estimate ``g`` and its weights, which give the
   pose filter's extra factor ``P(g | x)`` of eq. (2) (:meth:`LimbFrame.log_likelihood`);
2. the pose filter weights its particles by ``P(z | x) P(g | x)``;
3. :meth:`EndEffectorLoop.output` fuses the pose filter's estimate with that frame's ``g``
   (:mod:`eetrack.inference.fusion`), when ``fuse`` is on.

The loop owns everything that lasts across frames (the limb filters, the history of estimates,
which frames' limbs entered the output); a frame's state is the :class:`LimbFrame` passed on
explicitly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eetrack.geometry.body import BodyShape
from eetrack.geometry.limbs import LIMB_JOINTS, LIMB_NAMES, limb_visibility
from eetrack.inference.endeffector_config import LimbCouplingConfig
from eetrack.inference.endeffectors import EndEffectorTracker, LimbEstimate
from eetrack.inference.fusion import fuse_end_effectors, joint_spread
from eetrack.motion.prior import MotionPrior
from eetrack.observation.image.features import FrameFeatures
from eetrack.observation.keypoints.keypoint_term import KeypointObservation
from eetrack.observation.limbs.appearance import appearance_from_frame, load_appearance
from eetrack.shapes import check_shape

__all__ = ["EndEffectorLoop", "LimbFrame", "NoLimbFrame", "NoLimbLoop", "kinematic_log_likelihood",
           "limb_loop", "limb_weights"]


def limb_weights(visibility: np.ndarray, full_views: float = 2.0) -> np.ndarray:
    """Weights of the four limbs in eq. (5) from their visibility.

    Parameters
    ----------
    visibility : ndarray of shape (4, C)
    full_views : float
        Visibility summed over the cameras at which a limb weighs fully.

    Returns
    -------
    ndarray of shape (4,)
        ``min(1, sum_k v_ik / full_views)``.
    """
    return np.minimum(1.0, np.asarray(visibility).sum(axis=1) / full_views)


def kinematic_log_likelihood(joints: np.ndarray, estimate: LimbEstimate, sigma_p_m: float,
                             sigma_dir_rad: float, weights: np.ndarray | None = None,
                             gate: float = np.inf) -> np.ndarray:
    """``log P(g | x)`` of eq. (5) for P poses, summed over the four limbs.

    Per limb, ``log N(f(x); g, Sigma_g)`` with ``Sigma_g = diag(s_p^2 I_3, s_d^2 I_2)``,
    ``s_p^2 = sigma_p^2 + tr(position_cov) / 3`` and ``s_d^2 = sigma_dir^2 +
    direction_std^2`` (the limb filter's own spread widens its constraint):

    ``-min(m^2, gate^2) / 2 - 5/2 log(2 pi) - 3 log s_p - 2 log s_d``,
    ``m^2 = |p(x) - p|^2 / s_p^2 + angle(d(x), d)^2 / s_d^2``

    with ``p`` the proximal joint and ``d`` the unit direction of the limb. The truncation at
    ``gate`` (infinite: the plain Gaussian) makes the constraint robust: poses far from a wrong
    ``g`` all get the same penalty, so the image decides between them.

    Parameters
    ----------
    joints : ndarray of shape (P, 15, 3)
        Joint positions of the pose particles.
    estimate : LimbEstimate
        The end-effector estimate ``g``.
    sigma_p_m, sigma_dir_rad : float
        Standard deviations of ``Sigma_g``.
    weights : ndarray of shape (4,), optional
        Per-limb exponents (e.g. :func:`limb_weights` of the estimate's visibility); default 1.
    gate : float
        Truncation of the Mahalanobis distance, standard deviations.

    Returns
    -------
    ndarray of shape (P,)
    """
    joints = np.asarray(joints, dtype=np.float64)
    check_shape(joints, ("P", 15, 3), "joints")
    if not (sigma_p_m > 0 and sigma_dir_rad > 0):
        raise ValueError("sigma_p_m and sigma_dir_rad must be positive")
    proximal = joints[:, LIMB_JOINTS[:, 0]]  # (P, 4, 3), f(x) of eq. (5)
    axis = joints[:, LIMB_JOINTS[:, 1]] - proximal
    d = axis / np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-12)
    g = estimate.directions  # (4, 3)
    angle = np.arctan2(np.linalg.norm(np.cross(d, g), axis=-1), np.sum(d * g, axis=-1))
    dp2 = np.sum((proximal - estimate.proximal) ** 2, axis=-1)
    var_p, var_d = estimate.constraint_variances(sigma_p_m, sigma_dir_rad)  # Sigma_g
    m2 = np.minimum(dp2 / var_p + angle**2 / var_d, gate**2)
    log_n = -0.5 * m2 - 2.5 * np.log(2 * np.pi) - 1.5 * np.log(var_p) - np.log(var_d)
    w = np.ones(len(LIMB_NAMES)) if weights is None else np.asarray(weights, dtype=np.float64)
    check_shape(w, (len(LIMB_NAMES),), "weights")
    return log_n @ w  # eq. (5), summed over the limbs


@dataclass(frozen=True, eq=False)
class LimbFrame:
    """The end-effectors of one frame: the estimate ``g`` and the weight of every limb in eq. (5).

    Attributes
    ----------
    estimate : LimbEstimate
    weights : ndarray of shape (4,)
        :func:`limb_weights` of the visibilities the estimate was made with.
    config : LimbCouplingConfig
        Gives ``Sigma_g`` and the truncation of eq. (5).
    """

    estimate: LimbEstimate
    weights: np.ndarray
    config: LimbCouplingConfig

    def log_likelihood(self, joints: np.ndarray) -> np.ndarray:
        """``log P(g | x)`` (eq. 5) of P poses' joints (P, 15, 3); returns (P,)."""
        cfg = self.config
        return kinematic_log_likelihood(joints, self.estimate, cfg.kinematic_sigma_p_m,
                                        cfg.kinematic_sigma_dir_rad, self.weights,
                                        cfg.kinematic_gate)

    @property
    def terms(self) -> tuple:
        """The frame's terms of the pose filter's posterior (eq. 2): ``P(g | x)``."""
        return (self.log_likelihood,)

    @property
    def evaluations(self) -> int:
        """The limb filters' likelihood evaluations of the frame (particles x cameras)."""
        return self.estimate.evaluations


class NoLimbFrame:
    """The frame of :class:`NoLimbLoop`: no term of the posterior, no evaluation."""

    terms: tuple = ()
    evaluations: int = 0


class EndEffectorLoop:
    """The four limb filters of ``ee`` across a sequence (module docstring).

    Parameters
    ----------
    tracker : EndEffectorTracker
        The limb filters; they are started here at ``initial_joints``.
    shape : BodyShape
    cameras : list of Camera
    initial_joints : ndarray of shape (15, 3)
        The known pose of the initialisation frame.

    Attributes
    ----------
    history : list of ndarray of shape (4, 2, 3)
        The limb estimates (proximal and distal joint) per frame, the initial pose's first.
    fused : list of ndarray of shape (4,) bool
        Per fused frame, which limbs entered the output.
    """

    def __init__(self, tracker: EndEffectorTracker, shape: BodyShape, cameras,
                 initial_joints: np.ndarray):
        self.tracker, self.shape, self.cameras = tracker, shape, cameras
        self.config = tracker.config.coupling
        tracker.initialise(initial_joints)
        self.history = [np.stack([initial_joints[LIMB_JOINTS[:, 0]],
                                  initial_joints[LIMB_JOINTS[:, 1]]], axis=1)]
        self.fused: list[np.ndarray] = []

    def step(self, features: FrameFeatures, images, previous_joints: np.ndarray,
             predicted_joints: np.ndarray, keypoints: KeypointObservation | None = None
             ) -> LimbFrame:
        """Track the limbs into the frame.

        Parameters
        ----------
        features : FrameFeatures
        images : callable
            Returns the frame's C images (H, W, 3) (read only by a loop that uses them).
        previous_joints : ndarray of shape (15, 3)
            The last output; gives the visibilities of Fig. 4.
        predicted_joints : ndarray of shape (15, 3)
            The pose filter's own last estimate, not fused with the limbs: the prediction the
            limb filters are reseeded from and bounded by, so that a drifting limb filter cannot
            move its own trust region.
        keypoints : KeypointObservation, optional
            The frame's keypoint term, for the limb filters
            (:meth:`EndEffectorTracker.step`).

        Returns
        -------
        LimbFrame
        """
        visibility = limb_visibility(previous_joints, self.shape, self.cameras)  # Fig. 4
        estimate = self.tracker.step(features, images(), visibility, predicted_joints, keypoints)
        self.history.append(np.stack([estimate.proximal, estimate.distal], axis=1))
        return LimbFrame(estimate, limb_weights(visibility, self.config.full_views), self.config)

    def output(self, frame: LimbFrame, pose_joints: np.ndarray, joints_of,
               particles: np.ndarray, logw: np.ndarray) -> np.ndarray:
        """The frame's output joints (15, 3): the pose fused with the frame's ``g``, if enabled.

        The spread of the pose particles (P, D) under ``logw`` (P,) enters the fusion; their
        joints ``joints_of(particles)`` (P, 15, 3) are computed only when fusing.
        """
        cfg = self.config
        if not cfg.fuse:
            return pose_joints
        pose_var = joint_spread(joints_of(particles), logw)
        fused, used = fuse_end_effectors(pose_joints, pose_var, frame.estimate, self.shape,
                                         cfg.kinematic_sigma_p_m, cfg.kinematic_sigma_dir_rad,
                                         frame.weights, cfg.fusion_sigma_pose_m,
                                         cfg.fusion_gate)
        self.fused.append(used)
        return fused

    def state(self) -> dict:
        """What changes as the limbs are tracked (arrays, lists, numbers), for a checkpoint.

        The limb filters' particles (4, P, 5), log weights (4, P) and last estimate (4, 5),
        their swap counts, :attr:`history` and :attr:`fused`; the generator is the tracker's.
        """
        t = self.tracker
        return {"particles": t.particles, "logw": t.logw, "estimate": t._estimate,
                "swap_counts": dict(t.swap_counts), "history": list(self.history),
                "fused": list(self.fused)}

    def restore(self, state: dict) -> None:
        """Go on from a :meth:`state` (of a loop built as this one was)."""
        t = self.tracker
        t.particles, t.logw = np.array(state["particles"]), np.array(state["logw"])
        t._estimate = np.array(state["estimate"])
        t.swap_counts = {k: int(v) for k, v in state["swap_counts"].items()}
        self.history, self.fused = list(state["history"]), list(state["fused"])

    def result_fields(self) -> dict:
        """The ``ee`` fields of :class:`eetrack.inference.run_state.TrackResult`."""
        return {"limbs": np.array(self.history), "swaps": dict(self.tracker.swap_counts),
                "limbs_fused": np.array(self.fused) if self.fused else None}


class NoLimbLoop:
    """The limb loop of the methods without limb filters (``pf``, ``apf``).

    It has :class:`EndEffectorLoop`'s methods: its frames add no term to the posterior, its
    output is the pose filter's estimate, it has no state to save and no result fields.
    """

    def step(self, features: FrameFeatures, images, previous_joints: np.ndarray,
             predicted_joints: np.ndarray, keypoints: KeypointObservation | None = None
             ) -> NoLimbFrame:
        """The frame, with nothing tracked (the images are not read)."""
        return NoLimbFrame()

    def output(self, frame: NoLimbFrame, pose_joints: np.ndarray, joints_of,
               particles: np.ndarray, logw: np.ndarray) -> np.ndarray:
        """The pose filter's joints (15, 3), as they are."""
        return pose_joints

    def state(self) -> None:
        """Nothing to save (a checkpoint's ``limbs`` is None)."""
        return None

    def restore(self, state: None) -> None:
        """Nothing to restore."""

    def result_fields(self) -> dict:
        """No ``ee`` fields of :class:`eetrack.inference.run_state.TrackResult`."""
        return {}


def limb_loop(config, prior: MotionPrior | None, shape: BodyShape, cameras, fps: float,
              rng: np.random.Generator, initial_joints: np.ndarray,
              initial_images) -> EndEffectorLoop | NoLimbLoop:
    """The limb filters of ``ee`` (:class:`NoLimbLoop` for the other methods).

    ``config`` is the run's :class:`eetrack.inference.tracker.TrackConfig` (its ``method``,
    ``appearance`` and ``endeffectors``).

    Their dynamics (eq. 9) come from the motion prior where it has them; their eigen-templates
    from ``config.appearance``.
    """
    if config.method != "ee":
        return NoLimbLoop()
    dynamics = (prior.limb_dynamics or None) if prior is not None else None
    if config.appearance == "initial":
        appearance = appearance_from_frame(initial_images, initial_joints, shape, cameras, rng)
    else:
        appearance = (None if config.appearance == "none"
                      else load_appearance(config.appearance))
    tracker = EndEffectorTracker(cameras, shape, fps, rng, config.endeffectors, dynamics,
                                 appearance)
    return EndEffectorLoop(tracker, shape, cameras, initial_joints)
