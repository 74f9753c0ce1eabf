r"""The end-effector trackers of the paper (section 3.2) and their coupling to the pose, eq. (5).

Four particle filters, one per limb of :data:`eetrack.geometry.limbs.LIMB_NAMES`, track the limb
states ``g_i = (p_i, alpha_i, beta_i)`` (:mod:`eetrack.geometry.limbs` defines the state and the
visibility of Fig. 4, :mod:`eetrack.motion.limb_dynamics` the dynamics of eq. (9) and
:mod:`eetrack.observation.limbs.limb_energy` the energies of eqs. (4), (10) and (11)). One frame of
:meth:`EndEffectorTracker.step`, for each limb:

1. resample and propagate the particles with eq. (9), the covariances turned into the heading of
   the pose tracker's predicted pose, and every particle kept within a trust region around the
   predicted limb (:func:`trust_region`: 15 cm, 46 degrees), so that a limb hidden in most views
   cannot diffuse away (eetrack's addition);
2. weight them by eq. (10), ``log P(z | g_i) = -E_i / T`` with ``E_i = alpha_a d_a + (1 - alpha_a)
   d_c`` summed over the cameras with the visibilities ``v_ik`` (eq. 11). The temperature ``T`` is
   not a fixed constant: as in the annealed particle filter (:func:`eetrack.inference.filters.
   annealed_step`) each layer's exponent ``1 / T`` is chosen so that the effective sample size is
   ``survival`` times the number of particles, which keeps the filter from degenerating whatever
   the scale of the energies (the number of cameras that see the limb, the image resolution).
   Where the sequence has 2D keypoints, the keypoint term of the limb's two joints is added to
   ``log P(z | g_i)`` (eetrack's addition, :meth:`EndEffectorTracker.log_likelihood`).
   With ``layers > 1`` the particles are resampled and diffused with shrinking noise between
   layers (Deutscher's annealing); ``layers = 1`` is SIR with that tempered likelihood;
3. the estimate is the weighted mean position and the normalised weighted mean direction.

The image edges each limb's chamfer term measures are those nearest to that limb's outline in the
predicted pose (:func:`eetrack.observation.limbs.limb_energy.limb_edge_points`); the predicted pose
is
the pose tracker's prediction with the four limbs placed at their own previous estimates.

Left/right confusion. The two shins (and, less often, the forearms) look alike, and the paper notes
that the trackers get confused when the shins cross. After every step each pair is tested against
the pose tracker's prediction: if the swapped assignment (left estimate with the predicted right
limb and vice versa) is nearer than the direct one by more than ``swap_margin_m`` (mean distance of
the proximal and distal joints), the two particle sets are exchanged and the swap is counted
(:attr:`EndEffectorTracker.swap_counts`).

The coupling of the limb estimates to the pose, eq. (5), is
:mod:`eetrack.inference.limb_constraint`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eetrack.geometry.body import BodyShape
from eetrack.geometry.cameras import Camera
from eetrack.geometry.limbs import (
    LIMB_JOINTS,
    LIMB_NAMES,
    LIMB_PART_INDEX,
    LIMB_TYPE_OF,
    direction_from_tilt,
    heading_yaw,
    limb_joints,
    limb_projection,
    limb_states_from_joints,
    limb_template,
    tilt_from_direction,
)
from eetrack.inference import filters
from eetrack.inference.endeffector_config import EndEffectorConfig
from eetrack.linalg import psd_sqrt
from eetrack.motion.limb_dynamics import limb_covariances, propagate_limb
from eetrack.observation.image.chamfer import chamfer_errors
from eetrack.observation.image.features import FrameFeatures
from eetrack.observation.image.point_grid import PointGrid, point_grid
from eetrack.observation.keypoints.keypoint_term import KeypointObservation
from eetrack.observation.limbs.appearance import AppearanceModel, grey_image
from eetrack.observation.limbs.limb_energy import appearance_energies, limb_edge_points, limb_energy
from eetrack.shapes import check_shape

__all__ = ["EndEffectorTracker", "LimbEstimate", "trust_region"]

#: the left/right pairs tested for swaps: (name, left limb index, right limb index)
PAIRS: tuple[tuple[str, int, int], ...] = (("forearm", 0, 1), ("shin", 2, 3))


@dataclass(frozen=True, eq=False)
class LimbEstimate:
    """The end-effector estimate ``g`` of one frame.

    Attributes
    ----------
    states : ndarray of shape (4, 5)
        ``(p, alpha, beta)`` of the limbs :data:`eetrack.geometry.limbs.LIMB_NAMES`.
    proximal, distal : ndarray of shape (4, 3)
        Elbows/knees and wrists/ankles of the estimate, metres.
    position_cov : ndarray of shape (4, 3, 3)
        Weighted covariance of the particles' proximal joints (m^2).
    direction_std_rad : ndarray of shape (4,)
        Weighted RMS angle between the particles' directions and the estimated one.
    visibility : ndarray of shape (4, C)
        The ``v_ik`` the particles were weighted with.
    ess : ndarray of shape (4,)
        Effective sample size of each filter's final weights.
    evaluations : int
        Image energy evaluations spent: limb particles x cameras x layers, summed over limbs.
    swapped : tuple of str
        The pairs (``"forearm"``, ``"shin"``) whose left and right estimates were exchanged.
    """

    states: np.ndarray
    proximal: np.ndarray
    distal: np.ndarray
    position_cov: np.ndarray
    direction_std_rad: np.ndarray
    visibility: np.ndarray
    ess: np.ndarray
    evaluations: int
    swapped: tuple[str, ...] = ()

    @property
    def directions(self) -> np.ndarray:
        """Unit limb directions, ndarray of shape (4, 3)."""
        return direction_from_tilt(self.states[:, 3:])

    def constraint_variances(self, sigma_p_m: float, sigma_dir_rad: float
                             ) -> tuple[np.ndarray, np.ndarray]:
        """``Sigma_g`` of eq. (5): the constraint's own spread plus the limb filter's.

        Returns
        -------
        var_p, var_d : ndarray of shape (4,)
            ``sigma_p^2 + tr(position_cov) / 3`` (m^2) and ``sigma_dir^2 + direction_std^2``
            (rad^2): an uncertain limb pulls less.
        """
        var_p = sigma_p_m**2 + np.trace(self.position_cov, axis1=1, axis2=2) / 3.0
        return var_p, sigma_dir_rad**2 + self.direction_std_rad**2


def _summary(particles: np.ndarray, logw: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, float]:
    """Mean state (5,), position covariance (3, 3) and direction spread of one limb filter."""
    w = np.exp(filters.normalise_log_weights(logw))
    p = w @ particles[:, :3]
    d = direction_from_tilt(particles[:, 3:])
    mean_d = w @ d
    mean_d /= max(np.linalg.norm(mean_d), 1e-12)
    dp = particles[:, :3] - p
    angle = np.arctan2(np.linalg.norm(np.cross(d, mean_d), axis=1), d @ mean_d)
    return (np.concatenate([p, tilt_from_direction(mean_d)]), (w[:, None] * dp).T @ dp,
            float(np.sqrt(w @ angle**2)))


class EndEffectorTracker:
    """Four limb particle filters (module docstring).

    Parameters
    ----------
    cameras : list of Camera
        C calibrated cameras.
    shape : BodyShape
        The subject's body: limb lengths and cone radii.
    fps : float
        Frame rate of the sequence (rescales the dynamics).
    rng : numpy.random.Generator
        The source of randomness (the tracker's seeded generator).
    config : EndEffectorConfig, optional
    dynamics : dict, optional
        Covariances of eq. (9) (:func:`eetrack.motion.limb_dynamics.fit_limb_dynamics`, e.g. the
        ``limb_dynamics`` of a motion prior); default
        :func:`eetrack.motion.limb_dynamics.default_limb_dynamics`.
    appearance : AppearanceModel, optional
        Eigen-templates for ``forearm`` and ``shin``; without them ``d_a`` is left out of eq. (10).

    Attributes
    ----------
    particles : ndarray of shape (4, P, 5)
        Current particles of the four filters.
    logw : ndarray of shape (4, P)
        Their normalised log weights.
    swap_counts : dict of str to int
        Left/right swaps so far per pair.
    """

    def __init__(self, cameras: list[Camera], shape: BodyShape, fps: float,
                 rng: np.random.Generator, config: EndEffectorConfig | None = None,
                 dynamics: dict | None = None, appearance: AppearanceModel | None = None):
        self.cameras = list(cameras)
        self.shape = shape
        self.rng = rng
        self.config = config or EndEffectorConfig()
        if appearance is not None:
            missing = sorted(set(LIMB_TYPE_OF) - set(appearance))
            if missing:
                raise ValueError(f"the appearance model lacks eigen-templates for {missing}")
        self.appearance = appearance
        sigma_p, sigma_dir = limb_covariances(dynamics, fps)
        self._sqrt_p = self.config.filters.noise_scale * psd_sqrt(sigma_p)
        self._sqrt_dir = self.config.filters.noise_scale * psd_sqrt(sigma_dir)
        self._templates = [limb_template(i, self.config.observation.contour_density)
                           for i in range(len(LIMB_NAMES))]
        self._radii = shape.radii_array()[LIMB_PART_INDEX]  # (4, 2)
        self.particles: np.ndarray | None = None
        self.logw: np.ndarray | None = None
        self.swap_counts = {name: 0 for name, _, _ in PAIRS}
        self._estimate: np.ndarray | None = None

    def initialise(self, joints: np.ndarray) -> None:
        """Start every filter at the limb states of a known pose (all particles equal).

        Parameters
        ----------
        joints : ndarray of shape (15, 3)
        """
        joints = np.asarray(joints, dtype=np.float64)
        check_shape(joints, (15, 3), "joints", finite=True)
        states = limb_states_from_joints(joints)  # (4, 5)
        P = self.config.filters.particles
        self.particles = np.repeat(states[:, None], P, axis=1)
        self.logw = np.full((len(LIMB_NAMES), P), -np.log(P))
        self._estimate = states

    def _check_step(self, features: FrameFeatures, images, visibility, predicted_joints):
        if self.particles is None:
            raise RuntimeError("EndEffectorTracker.step before initialise")
        C = len(self.cameras)
        visibility = np.asarray(visibility, dtype=np.float64)
        check_shape(visibility, (len(LIMB_NAMES), C), "visibility", finite=True)
        predicted = np.asarray(predicted_joints, dtype=np.float64)
        check_shape(predicted, (15, 3), "predicted_joints", finite=True)
        if features.distance.shape[0] != C or (self.appearance is not None
                                               and len(images) != C):
            raise ValueError(f"features and images must cover the {C} cameras")
        return visibility, predicted

    def step(self, features: FrameFeatures, images: list[np.ndarray], visibility: np.ndarray,
             predicted_joints: np.ndarray, keypoints: KeypointObservation | None = None
             ) -> LimbEstimate:
        """Track the four limbs into a new frame.

        Parameters
        ----------
        features : FrameFeatures
            Edges and distance transforms of the frame in the C cameras.
        images : list of C ndarrays of shape (H, W, 3) uint8 BGR
            The frame (read only with an appearance model).
        visibility : ndarray of shape (4, C)
            ``v_ik`` from the previous frame's pose
            (:func:`eetrack.geometry.limbs.limb_visibility`).
        predicted_joints : ndarray of shape (15, 3)
            The pose tracker's prediction for this frame: gives the heading of the dynamics, the
            body around the limbs for the edge attribution and the reference of the swap test.
        keypoints : KeypointObservation, optional
            The frame's 2D keypoint term (15 joints); with ``config.keypoints`` each limb's
            particles are also weighted by its two joints' detections (:meth:`log_likelihood`).

        Returns
        -------
        LimbEstimate
        """
        visibility, predicted = self._check_step(features, images, visibility, predicted_joints)
        filt, obs = self.config.filters, self.config.observation
        yaw = float(heading_yaw(predicted))
        around = predicted.copy()  # the limbs at their own previous estimates
        proximal, distal = limb_joints(self._estimate, self.shape)
        around[LIMB_JOINTS[:, 0]], around[LIMB_JOINTS[:, 1]] = proximal, distal
        edges = [point_grid(limb, obs.edge_max_distance_px)  # bucketed once for all layers
                 for limb in limb_edge_points(features.edges, around, self.shape, self.cameras,
                                              obs.band_px, obs.edge_points)]
        greys = ([grey_image(image) for image in images] if self.appearance is not None
                 and obs.alpha_a > 0 else None)
        prediction = limb_states_from_joints(predicted)  # (4, 5)
        self._reseed(prediction)
        use = keypoints is not None and obs.keypoints and keypoints.active
        limb_keypoints = [keypoints.subset(LIMB_JOINTS[i]) if use else None
                          for i in range(len(LIMB_NAMES))]  # once per frame, not per layer
        evaluations = 0
        for i in range(len(LIMB_NAMES)):

            def propagate(states, scale, rng, i=i):
                states = propagate_limb(states, self._sqrt_p[i], self._sqrt_dir[i], yaw, scale,
                                        rng)
                return trust_region(states, prediction[i], filt.trust_radius_m,
                                    filt.trust_angle_rad)

            def log_likelihood(states, i=i):
                return self.log_likelihood(i, states, features, greys, visibility[i], edges[i],
                                           limb_keypoints[i])

            result = filters.annealed_step(self.particles[i], self.logw[i], propagate,
                                           log_likelihood, self.rng, layers=filt.layers,
                                           survival=filt.survival, resample=filt.resample)
            self.particles[i], self.logw[i] = result.particles, result.logw
            evaluations += result.n_evaluations * len(self.cameras)  # every particle in every view
        swapped, summaries = self._resolve_swaps(predicted)
        states = np.array([s[0] for s in summaries])
        self._estimate = states
        proximal, distal = limb_joints(states, self.shape)
        return LimbEstimate(
            states=states, proximal=proximal, distal=distal,
            position_cov=np.array([s[1] for s in summaries]),
            direction_std_rad=np.array([s[2] for s in summaries]), visibility=visibility,
            ess=np.array([filters.effective_sample_size(w) for w in self.logw]),
            evaluations=evaluations, swapped=swapped)

    def _reseed(self, predicted_states: np.ndarray) -> None:
        """Interleave with the pose tracker (Fig. 1).

        The ``reseed_fraction`` lightest particles of every limb filter restart at the limb of the
        pose tracker's prediction. A limb filter that has lost its limb cannot find it again on
        its own; the pose, which sees the whole body, gives it a way back. Weights are reset to
        uniform.

        Parameters
        ----------
        predicted_states : ndarray of shape (4, 5)
        """
        P = self.particles.shape[1]
        k = round(self.config.filters.reseed_fraction * P)
        if k == 0:
            return
        for i in range(len(LIMB_NAMES)):
            lightest = np.argsort(self.logw[i])[:k]
            self.particles[i, lightest] = predicted_states[i]
        self.logw[:] = -np.log(P)

    def log_likelihood(self, limb: int, states: np.ndarray, features: FrameFeatures,
                       greys: list[np.ndarray] | None, visibility: np.ndarray,
                       edge_points: list[np.ndarray] | PointGrid,
                       keypoints: KeypointObservation | None = None) -> np.ndarray:
        """What a limb filter weights its particles by: ``-E_i`` of eq. (10), plus keypoints.

        eetrack's addition: with a keypoint term (the pose filter's, restricted to the limb's
        two joints by :meth:`KeypointObservation.subset`), the limb's proximal and distal
        joints are scored against their 2D detections by the same robust residual and weight.
        On a real recording the
        edges of clothes and background pull a forearm filter off the arm within a second;
        the detections of the elbow and wrist hold it (docs/results.md).

        Parameters
        ----------
        limb, states, features, greys, visibility, edge_points
            As in :meth:`energy`.
        keypoints : KeypointObservation, optional
            The frame's keypoint term of the limb's proximal and distal joint (J = 2); None
            leaves eq. (10) alone.

        Returns
        -------
        ndarray of shape (N,)
        """
        loglik = -self.energy(limb, states, features, greys, visibility, edge_points)
        if keypoints is None:
            return loglik
        proximal, distal = self._limb_ends(limb, states)
        return loglik + keypoints(np.stack([proximal, distal], 1))

    def _limb_ends(self, limb: int, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Proximal and distal joints (N, 3) of one limb's states (N, 5)."""
        proximal = states[:, :3]
        length = self.shape.lengths[LIMB_NAMES[limb]]
        return proximal, proximal + length * direction_from_tilt(states[:, 3:])

    def energy(self, limb: int, states: np.ndarray, features: FrameFeatures,
               greys: list[np.ndarray] | None, visibility: np.ndarray,
               edge_points: list[np.ndarray] | PointGrid) -> np.ndarray:
        """The energy of eqs. (10)-(11) of one limb's particles.

        Parameters
        ----------
        limb : int
            Index in :data:`eetrack.geometry.limbs.LIMB_NAMES`.
        states : ndarray of shape (N, 5)
        features : FrameFeatures
        greys : list of C ndarrays of shape (H, W) float32, or None
            Grey frames for the appearance term (None: edges only).
        visibility : ndarray of shape (C,)
            ``v_ik`` of the limb.
        edge_points : list of C ndarrays of shape (M_k, 2), or PointGrid
            The limb's image edges (:func:`eetrack.observation.limbs.limb_energy.limb_edge_points`),
            or a grid of them (:func:`eetrack.observation.image.point_grid.point_grid`).

        Returns
        -------
        ndarray of shape (N,)
        """
        obs = self.config.observation
        proximal, distal = self._limb_ends(limb, states)
        proj = limb_projection(proximal, distal, self._radii[limb], self.cameras)
        d_c = chamfer_errors(proj, self._templates[limb], features.distance, edge_points,
                             obs.max_distance_px, obs.edge_max_distance_px)  # eq. (4)
        if greys is None:
            return limb_energy(d_c, visibility)
        d_a = appearance_energies(proj, greys, self.appearance[LIMB_TYPE_OF[limb]],
                                  obs.appearance_max)
        return limb_energy(d_c, visibility, d_a, obs.alpha_a)

    def _resolve_swaps(self, predicted: np.ndarray) -> tuple[tuple[str, ...], list[tuple]]:
        """Exchange left/right particle sets whose swapped assignment fits the prediction better.

        Parameters
        ----------
        predicted : ndarray of shape (15, 3)

        Returns
        -------
        swapped : tuple of str
            The pairs swapped.
        summaries : list of tuple
            :func:`_summary` of every limb filter after the swaps.
        """
        summaries = [_summary(self.particles[i], self.logw[i]) for i in range(len(LIMB_NAMES))]
        states = np.array([s[0] for s in summaries])
        proximal, distal = limb_joints(states, self.shape)
        ends = np.stack([proximal, distal], axis=1)  # (4, 2, 3)
        target = predicted[LIMB_JOINTS]  # (4, 2, 3)

        def cost(a, b):  # mean distance of estimate a's joints to the predicted limb b
            return float(np.linalg.norm(ends[a] - target[b], axis=-1).mean())

        swapped = []
        for name, left, right in PAIRS:
            direct = cost(left, left) + cost(right, right)
            crossed = cost(left, right) + cost(right, left)
            if crossed + self.config.filters.swap_margin_m < direct:
                self.particles[[left, right]] = self.particles[[right, left]]
                self.logw[[left, right]] = self.logw[[right, left]]
                summaries[left], summaries[right] = summaries[right], summaries[left]
                self.swap_counts[name] += 1
                swapped.append(name)
        return tuple(swapped), summaries


def trust_region(states: np.ndarray, predicted: np.ndarray, radius_m: float, angle_rad: float
                 ) -> np.ndarray:
    """Limb states moved into the trust region around the pose tracker's predicted limb.

    A limb filter sees only its limb; when the limb is hidden in most views (an arm behind the
    torso) nothing in eq. (10) stops its particles from diffusing away, and a filter that has
    drifted attracts the edges near its own estimate and stays lost. The pose tracker's
    prediction, which sees the whole body, bounds the search: a proximal joint further than
    ``radius_m`` from the predicted one is pulled back onto that sphere, and a direction more than
    ``angle_rad`` from the predicted direction is turned back onto that cone (in the plane of
    the two directions). Inside the region the particles are left alone. (eetrack's addition.)

    Parameters
    ----------
    states : ndarray of shape (N, 5)
    predicted : ndarray of shape (5,)
        The limb state of the predicted pose.
    radius_m, angle_rad : float

    Returns
    -------
    ndarray of shape (N, 5)
    """
    out = np.array(states, dtype=np.float64)
    offset = out[:, :3] - predicted[:3]
    distance = np.linalg.norm(offset, axis=1, keepdims=True)
    out[:, :3] = predicted[:3] + offset * np.minimum(1.0, radius_m / np.maximum(distance, 1e-12))
    d = direction_from_tilt(out[:, 3:])
    d0 = direction_from_tilt(predicted[3:])
    angle = np.arccos(np.clip(d @ d0, -1.0, 1.0))
    far = angle > angle_rad
    if far.any():
        # d = cos(a) d0 + sin(a) u with u the unit vector orthogonal to d0 in their plane
        u = d[far] - np.cos(angle[far])[:, None] * d0
        norm = np.linalg.norm(u, axis=1, keepdims=True)
        u = np.where(norm > 1e-12, u / np.maximum(norm, 1e-12), _orthogonal(d0))
        d[far] = np.cos(angle_rad) * d0 + np.sin(angle_rad) * u
        out[far, 3:] = tilt_from_direction(d[far])
    return out


def _orthogonal(d: np.ndarray) -> np.ndarray:
    """A unit vector orthogonal to the unit vector ``d`` (3,)."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    v = np.cross(d, helper)
    return v / np.linalg.norm(v)


