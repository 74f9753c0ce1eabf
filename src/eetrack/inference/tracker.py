"""Pose tracking over a sequence: the particle filters of the paper, frame by frame, then offline.

One frame (eq. 2): resample the previous particle set, propagate it with the motion model (the
random walk or the PCA prior, :mod:`eetrack.motion`), weight it by the image terms (the chamfer
model of eqs. (3)-(4), :mod:`eetrack.observation.image.chamfer`, and the silhouette term) and,
where there are 2D keypoints, the keypoint term (:mod:`eetrack.observation.keypoints`), and take
the weighted mean as the estimate. ``pf`` is sequential importance resampling with one weighting
per frame; ``apf`` is the annealed particle filter (L layers). Every likelihood call is counted
per particle and camera, so that methods can be compared at an equal budget.

With ``ee`` the limb filters run first in every frame, the pose particles are weighted by
``P(z|x) P(g|x)`` (eq. 2), and the frame's output joints are the pose filter's estimate fused with
the limb estimates (:mod:`eetrack.inference.limb_constraint`; ``[endeffectors] fuse = false``
returns the pose filter's estimate alone, as the paper does).

The run starts (:func:`_start`, :mod:`eetrack.inference.start`) from the ground truth of its first
frame where the sequence has it (the HumanEva protocol; that frame is not counted in the error),
else from the triangulated keypoints. Where there are keypoints the loss of the subject is
detected and the filter restarted (:mod:`eetrack.inference.recovery`), and after the last frame
the whole trajectory is refined at once (:mod:`eetrack.inference.refine`).
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache, partial

import numba
import numpy as np
from tqdm.auto import tqdm

from eetrack.config.configfile import check_fields
from eetrack.geometry.body import PART_NAMES, BodyShape
from eetrack.geometry.kinematics import impose_lengths
from eetrack.geometry.projection import default_template, label_image, project_parts
from eetrack.inference import filters
from eetrack.inference.checkpoint import Checkpoint
from eetrack.inference.endeffector_config import EndEffectorConfig
from eetrack.inference.limb_constraint import limb_loop
from eetrack.inference.methods import (
    ANNEALED,
    DEFAULT_CONTOUR_DENSITY,
    DEFAULT_PARTICLES,
    KEYPOINT_PARTICLES,
    METHODS,
)
from eetrack.inference.recovery import (
    RecoveryConfig,
    disagreement_mm,
    far_limbs,
    limbs_to_restart,
    reseed,
)
from eetrack.inference.refine import RefineConfig, refine_trajectory
from eetrack.inference.run_state import RunState, TrackResult
from eetrack.inference.start import INIT_MODES, Start, complete_joints, first_rooted, measure_body
from eetrack.io.keypoints import Keypoints2D
from eetrack.io.plausibility import check_views
from eetrack.io.sequence import body_shape_for
from eetrack.motion.prior import MotionPrior, load_prior
from eetrack.motion.random_walk import RandomWalk, RandomWalkConfig
from eetrack.observation.image.chamfer import ChamferConfig
from eetrack.observation.image.features import FeatureConfig, FeatureExtractor
from eetrack.observation.image.image_model import ImageObservation
from eetrack.observation.image.silhouette import (
    INTERIOR_PER_PART,
    SilhouetteConfig,
    interior_template,
)
from eetrack.observation.keypoints.keypoint_term import (
    KeypointConfig,
    SubjectKeypoints,
    subject_keypoints,
)
from eetrack.threads import tracking_threads

__all__ = ["FramePosterior", "TrackConfig", "check_backend", "state_model", "track"]


@dataclass(frozen=True)
class TrackConfig:
    """Everything that defines a tracking run.

    Attributes
    ----------
    method : {"pf", "apf", "ee"}
        ``pf``: SIR; ``apf``: annealed particle filter; ``ee``: the paper's method, the annealed
        pose filter weighted by ``P(z|x) P(g|x)`` with the end-effector estimate ``g`` of four
        limb filters (eq. 2).
    particles : int
        Pose particles per layer; 0 takes the method's default (:data:`DEFAULT_PARTICLES`).
    layers : int
        Annealing layers of ``apf`` and ``ee`` (``pf`` uses one weighting per frame).
    survival : float
        Target survival rate of every annealing layer.
    coarse_fraction : float
        In [0, 1): where 2D keypoints weight the particles, the share of the annealing layers,
        the first ones (``floor(coarse_fraction * layers)``, at most ``layers - 2``,
        :meth:`coarse_layers_for`), that
        weight the particles with the image term computed on thinned point sets
        (``coarse_density``); the later layers, where the diffusion is small and the particles
        gather at the mode, use the full ones (:func:`eetrack.inference.filters.annealed_step`).
        0: every layer uses the full ones. Without keypoints every layer does (the thinned
        image term alone lost the subject of a test render), and so does every layer of ``pf``
        and ``ee``.
    coarse_density : float
        In (0, 1]: the coarse layers' share of every point set of the image term: the contour
        template's samples, the image edge points of eq. (4), the silhouette's interior samples
        and foreground points.
    seed : int
        Seed of the tracker's random generator.
    init : {"default", "groundtruth", "auto"}
        Initialisation of the first frame (:mod:`eetrack.inference.start`): ``groundtruth``
        (the HumanEva protocol), ``auto`` (triangulated 2D keypoints) or ``default``: ground
        truth when the sequence has it at the first frame, else ``auto``.
    start_frames : int
        Frames whose triangulated keypoints measure the body for ``auto``.
    settle_frames : int
        Offline, for a start from keypoints that completed joints they give in other frames
        (:meth:`Start.unsettled`: such a filter takes frames to settle) and a method that can
        track back in time (``apf``, ``pf``; not ``ee``): after the run, the frames up to
        ``settle_frames`` past the start frame are tracked a second time, back from the run's
        estimate there, and replace the first pass's (:meth:`RunState.settled`). 0: off.
    prior : str
        "none" (random walk over the 36-DOF pose) or the path of a motion prior ``.npz``; its
        limb dynamics (eq. 9) drive the limb filters of ``ee``.
    appearance : str
        Eigen-templates of the limb filters of ``ee``: the path of a model
        (``eetrack train-appearance``), "initial" (learned from the initialisation frame,
        :func:`eetrack.observation.limbs.appearance.appearance_from_frame`) or "none" (edges alone,
        which lets the limbs drift).
    resample : str
        Resampling scheme (:data:`eetrack.inference.filters.RESAMPLERS`).
    features, chamfer, silhouette, keypoints, dynamics, endeffectors, recovery, refine
        Image features, the observation model (eq. 4, the silhouette and the keypoint terms),
        the random-walk motion model, the limb filters of ``ee``, the loss detection and the
        offline refinement of the trajectory.
    """

    method: str = "apf"
    particles: int = 0
    layers: int = 10
    survival: float = 0.5
    coarse_fraction: float = 0.7
    coarse_density: float = 0.3
    seed: int = 0
    init: str = "default"
    start_frames: int = 30
    settle_frames: int = 10
    prior: str = "none"
    appearance: str = "initial"
    resample: str = "systematic"
    features: FeatureConfig = field(default_factory=FeatureConfig)
    chamfer: ChamferConfig = field(default_factory=ChamferConfig)
    silhouette: SilhouetteConfig = field(default_factory=SilhouetteConfig)
    keypoints: KeypointConfig = field(default_factory=KeypointConfig)
    dynamics: RandomWalkConfig = field(default_factory=RandomWalkConfig)
    endeffectors: EndEffectorConfig = field(default_factory=EndEffectorConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.init not in ("default", *INIT_MODES):
            raise ValueError(f"init must be one of {('default', *INIT_MODES)}, got "
                             f"{self.init!r}")
        check_fields(self, counts=("layers", "start_frames"),
                     nonnegative=("particles", "seed", "settle_frames"))
        if not 0.0 < self.coarse_density <= 1.0:
            raise ValueError(f"coarse_density must lie in (0, 1], got {self.coarse_density}")
        if not 0.0 <= self.coarse_fraction < 1.0:
            raise ValueError(f"coarse_fraction must lie in [0, 1) (the last layer weights with "
                             f"the full point sets), got {self.coarse_fraction}")
        if not 0.0 < self.survival <= 1.0:
            raise ValueError(f"survival must be in (0, 1], got {self.survival}")
        if self.resample not in filters.RESAMPLERS:
            raise ValueError(f"resample must be one of {sorted(filters.RESAMPLERS)}, got "
                             f"{self.resample!r}")

    @property
    def n_particles(self) -> int:
        """Pose particles per layer without 2D keypoints: ``particles``, or the method's default.

        Where 2D keypoints weight the particles, :meth:`particles_for` gives the count.
        """
        return self.particles or DEFAULT_PARTICLES[self.method]

    def particles_for(self, keypoints: bool) -> int:
        """Pose particles per layer: ``particles``, or the method's default for the run.

        ``keypoints``: whether 2D keypoints weight the particles (the keypoint term is on),
        which narrows the posterior (:data:`eetrack.inference.methods.KEYPOINT_PARTICLES`).
        """
        return self.particles or (KEYPOINT_PARTICLES if keypoints else DEFAULT_PARTICLES)[
            self.method]

    @property
    def contour_density(self) -> float:
        """Density of the pose filter's contour template.

        ``chamfer.contour_density``, or the method's default (:data:`DEFAULT_CONTOUR_DENSITY`).
        """
        return self.chamfer.contour_density or DEFAULT_CONTOUR_DENSITY[self.method]

    @property
    def n_layers(self) -> int:
        """Weightings of the pose particles per frame: ``layers`` for ``apf`` and ``ee``."""
        return 1 if self.method == "pf" else self.layers

    def coarse_layers_for(self, keypoints: bool) -> int:
        """The annealing layers that weight with thinned point sets (``coarse_fraction``).

        ``floor(coarse_fraction * layers)``, leaving at least the last two layers on the full
        point sets; ``keypoints`` as in :meth:`particles_for`: without them, none. Only ``apf``
        (``ee``, whose limb filters also guide its pose filter, was not measured with them).
        """
        if self.method != "apf" or not keypoints:
            return 0
        return max(0, min(int(self.coarse_fraction * self.layers), self.layers - 2))

    @property
    def limb_weightings(self) -> int:
        """Limb-particle weightings per frame of the four limb filters (``ee``; else 0)."""
        if self.method != "ee":
            return 0
        return 4 * self.endeffectors.filters.particles * self.endeffectors.filters.layers

    @property
    def weightings_per_frame(self) -> int:
        """Particle weightings per frame, pose and limbs: the budget (times the cameras)."""
        return self.n_particles * self.n_layers + self.limb_weightings


def state_model(config: TrackConfig, shape: BodyShape, fps: float,
                prior: MotionPrior | None = None):
    """The pose state model.

    Without a prior: the random walk over the 36-DOF pose (:class:`RandomWalk`); with one (read
    from ``config.prior`` by :func:`load_prior`), tracked in ``(r, o, y~)``
    (:mod:`eetrack.motion.prior`, eqs. 6-8).
    """
    if prior is None:
        return RandomWalk(config.dynamics, shape, fps)
    return prior.state_model(shape, fps)


def _model_masks(joints: np.ndarray, shape: BodyShape, cameras) -> list[np.ndarray]:
    proj = project_parts(joints, shape.radii_array(), cameras)
    return [label_image(proj, 0, c, cam.size) >= 0 for c, cam in enumerate(cameras)]


def _start(sequence, config: TrackConfig, frames, keypoints: SubjectKeypoints | None
           ) -> Start:
    """The initialisation of the run (:mod:`eetrack.inference.start`)."""
    t0 = frames[0]
    gt = sequence.groundtruth
    has_truth = gt is not None and bool(gt.valid[t0])
    mode = config.init if config.init != "default" else ("groundtruth" if has_truth else "auto")
    if config.init == "default" and gt is not None and not has_truth:
        warnings.warn(f"{sequence.path / 'groundtruth.npz'}: no valid pose at frame {t0}: the "
                      "run starts from the 2D keypoints (--init auto)", stacklevel=3)
    if mode == "groundtruth":
        if gt is None:
            raise ValueError(f"{sequence.path}: has no groundtruth.npz, which --init groundtruth "
                             "needs (--init auto starts from the 2D keypoints)")
        if not has_truth:
            raise ValueError(f"{sequence.path}: --init groundtruth needs valid ground truth at "
                             f"frame {t0}")
        shape = body_shape_for(sequence, gt.joints[t0])
        return Start("groundtruth", t0, shape, impose_lengths(gt.joints[t0], shape))
    if keypoints is None:
        raise ValueError(f"{sequence.path}: --init auto needs 2D keypoints (keypoints2d.npz in "
                         f"the sequence, written by `eetrack detect`, or --keypoints DIR)")
    shape, measured, assumed = measure_body(keypoints.joints[:config.start_frames], sequence,
                                            sequence.cameras, keypoints.layout)
    row = first_rooted(keypoints.joints)  # the frames before it are tracked back from it
    if row is None or (row and config.method == "ee"):
        later = (f"; start at frame {frames[row]} (--frames {frames[row]}:), the first where "
                 "they are (ee tracks forward only)" if row is not None else " in any frame")
        raise ValueError(f"{sequence.path}: frame {t0}: the keypoints do not triangulate the "
                         f"pelvis, hips and thorax{later}")
    joints, completed = complete_joints(keypoints.joints, row, shape)
    check_views(joints, sequence.cameras, sequence.path / "calibration.toml", frames[row],
                "the start pose triangulated from the keypoints")
    return Start("auto", frames[row], shape, joints, measured, completed, assumed)


def track(sequence, config: TrackConfig, frames: range | None = None, progress: bool = False,
          keypoints: Keypoints2D | None = None, checkpoint: Checkpoint | None = None
          ) -> TrackResult:
    """Track the pose through a sequence.

    Parameters
    ----------
    sequence : eetrack.io.sequence.SequenceFolder
        With ground truth at the first frame of ``frames`` for ``init = "groundtruth"``.
    config : TrackConfig
    frames : range, optional
        Frames to track (default: all); the first is the initialisation frame.
    progress : bool
        Show a progress bar.
    keypoints : Keypoints2D, optional
        2D keypoints of the sequence's cameras; default: the sequence's ``keypoints2d.npz`` when
        it has one. They start the run (``init = "auto"``), weight the particles
        (``[keypoints]``) and let the tracker notice and recover a lost subject
        (``[recovery]``).
    checkpoint : Checkpoint, optional
        Save the state every ``checkpoint.every`` frames; with ``checkpoint.resume``, go on
        from a saved state (:mod:`eetrack.inference.checkpoint`).

    Returns
    -------
    TrackResult

    Notes
    -----
    A run uses numba's threads (``NUMBA_NUM_THREADS``) and no others: BLAS and OpenCV run on
    one thread meanwhile (:func:`eetrack.threads.tracking_threads`).
    """
    frames = range(sequence.n_frames) if frames is None else frames
    if len(frames) < 2:
        raise ValueError(f"need at least two frames to track, got {len(frames)}")
    check_backend(config)
    with tracking_threads():  # the refinement too: its bits must not depend on BLAS's threads
        keypoints = keypoints if keypoints is not None else sequence.keypoints
        subject = (None if keypoints is None else subject_keypoints(
            keypoints, sequence.cameras, frames, config.keypoints.min_confidence))
        result = _track(sequence, config, frames, progress, subject, checkpoint)
        return _refined(result, sequence, config, subject)


def _refined(result: TrackResult, sequence, config: TrackConfig,
             subject: SubjectKeypoints | None) -> TrackResult:
    """The result with its joints refined over the whole trial (:mod:`eetrack.inference.refine`).

    Only where there are 2D keypoints (the subject's, over the tracked frames) and
    ``[refine] enabled``; the poses stay the filter's.
    """
    if not config.refine.enabled or subject is None:
        return result
    joints, info = refine_trajectory(result.joints, subject.xy, subject.confidence,
                                     sequence.cameras, sequence.fps, config.refine)
    return dataclasses.replace(result, joints=joints, refinement=info)


def check_backend(config: TrackConfig) -> None:
    """Refuse ``[chamfer] backend = "cuda"`` in one line where it cannot run.

    Nothing to check for ``cpu``. For ``cuda``: a usable GPU (numba-cuda, driver, device), the
    kernels' start-up check on it (:func:`eetrack.observation.image.cuda_backend.self_check`, once
    per process), then the per-thread buffers against the template and the point counts.
    :func:`track` calls it first; the command line calls it before anything else.

    Raises
    ------
    ValueError
        Starting with ``[chamfer] backend = "cuda":``.
    """
    if config.chamfer.backend != "cuda":
        return
    from eetrack.observation.image.cuda_backend import check_sizes  # numba.cuda: a second to import

    problem = _gpu_problem()
    if problem is not None:
        raise ValueError(f'[chamfer] backend = "cuda": {problem} (use backend = "cpu")')
    try:
        check_sizes(default_template(config.contour_density).n_points, len(PART_NAMES),
                    config.chamfer.edge_points, config.silhouette.foreground_points)
    except ValueError as err:
        raise ValueError(f'[chamfer] backend = "cuda": {err}') from None


@cache
def _gpu_problem() -> str | None:
    """Why the GPU cannot be used, or None (asked once per process: the check runs kernels)."""
    from eetrack.observation.image.cuda_backend import cuda_problem, self_check

    return cuda_problem() or self_check()


@dataclass(frozen=True, eq=False)
class FramePosterior:
    """``log P(z | x) P(g | x)`` of eq. (2) for one frame's pose particles: its terms' sum.

    Attributes
    ----------
    joints_of : callable
        The state model's particles (P, D) -> their joints (P, 15, 3).
    terms : tuple of callables
        Joints (P, 15, 3) -> log-likelihood (P,), summed in this order: the image term
        ``P(z | x)`` first, then the keypoint term where the frame has one, then the limbs'
        ``P(g | x)`` (eq. 5) for ``ee``.
    """

    joints_of: Callable
    terms: tuple

    def __call__(self, particles: np.ndarray) -> np.ndarray:
        """The log posterior (up to a constant) of particles (P, D); returns (P,)."""
        pose_joints = self.joints_of(particles)
        loglik = self.terms[0](pose_joints)
        for term in self.terms[1:]:
            loglik = loglik + term(pose_joints)
        return loglik


class _FrameLoop:
    """The frames of a run one after another: what stays fixed over the run, and one frame.

    Parameters
    ----------
    config : TrackConfig
    model : RandomWalk or a prior's state model
    shape : BodyShape
    cameras : list of Camera
    extractor : FeatureExtractor
    rng : numpy.random.Generator
    limbs : EndEffectorLoop or NoLimbLoop
    subject : SubjectKeypoints or None
    """

    def __init__(self, config: TrackConfig, model, shape: BodyShape, cameras, extractor,
                 rng: np.random.Generator, limbs, subject: SubjectKeypoints | None):
        self.config, self.model, self.shape, self.cameras = config, model, shape, cameras
        self.extractor, self.rng, self.limbs, self.subject = extractor, rng, limbs, subject
        self.use_keypoints = subject is not None and config.keypoints.weight > 0
        self.particles = config.particles_for(self.use_keypoints)
        self.template = default_template(config.contour_density)
        self.interior = interior_template()
        self.coarse_layers = config.coarse_layers_for(self.use_keypoints)
        thin = config.coarse_density  # the coarse layers' point sets (coarse_fraction)
        self.coarse = (default_template(config.contour_density * thin),
                       interior_template(max(1, round(INTERIOR_PER_PART * thin))),
                       dataclasses.replace(config.chamfer,
                                           edge_points=round(config.chamfer.edge_points * thin)),
                       dataclasses.replace(config.silhouette, foreground_points=round(
                           config.silhouette.foreground_points * thin))
                       ) if self.coarse_layers else None
        self.recover = subject is not None and config.recovery.enabled
        self.limbs_recover = (self.recover and config.recovery.limbs
                              and isinstance(model, RandomWalk)  # the state is the pose
                              and len(cameras) >= config.recovery.limb_cameras)

    def filter_step(self, particles: np.ndarray, logw: np.ndarray,
                    posterior: FramePosterior, coarse: FramePosterior | None = None
                    ) -> filters.StepResult:
        """One step of the method's pose filter (annealed or SIR) weighted by ``posterior``.

        ``coarse``: the posterior of the first ``self.coarse_layers`` layers.
        """
        config = self.config
        if config.method in ANNEALED:
            return filters.annealed_step(particles, logw, self.model.propagate, posterior,
                                         self.rng, layers=config.layers,
                                         survival=config.survival, resample=config.resample,
                                         coarse=coarse, coarse_layers=self.coarse_layers)
        return filters.sir_step(particles, logw, self.model.propagate, posterior, self.rng,
                                resample=config.resample)

    def track_frame(self, t: int, state: RunState, following: int | None) -> None:
        """Track frame ``t`` and append it to ``state``; ``following``: the frame to prefetch."""
        config, model, cameras = self.config, self.model, self.cameras
        start_time = time.perf_counter()
        feats = self.extractor(t)
        if following is not None:  # decoded and filtered while this frame is tracked
            self.extractor.prefetch(following)
        image = ImageObservation.for_frame(cameras, self.shape, self.template, self.interior,
                                           feats, state.joints[-1], config.chamfer,
                                           config.silhouette, config.features.max_distance_px)
        seen = (self.subject.observation(t, cameras, config.keypoints) if self.use_keypoints
                else None)
        # the end-effectors g of the frame, then P(z|x) P(g|x), eq. (2)
        frame = self.limbs.step(feats, partial(self.extractor.images, t), state.joints[-1],
                                state.pose_joints, seen)
        keypoint_terms = (seen,) if seen is not None and seen.active else ()
        posterior = FramePosterior(model.joints, (image, *keypoint_terms, *frame.terms))
        coarse, coarse_image = None, None
        if self.coarse_layers:  # the same terms, fewer samples
            template, interior, chamfer, silhouette = self.coarse
            coarse_image = ImageObservation.for_frame(
                cameras, self.shape, template, interior, feats, state.joints[-1], chamfer,
                silhouette, config.features.max_distance_px)
            coarse = FramePosterior(model.joints, (coarse_image, *keypoint_terms, *frame.terms))
        step = self.filter_step(state.particles, state.logw, posterior, coarse)
        if self.recover:
            step = self._recovered(t, state, step, posterior, coarse)
        state.particles, state.logw = step.particles, step.logw
        state.poses.append(step.estimate)
        state.pose_joints = model.joints(step.estimate[None])[0]
        state.joints.append(self.limbs.output(frame, state.pose_joints, model.joints,
                                              state.particles, state.logw))
        state.seconds.append(time.perf_counter() - start_time)
        state.limb_evaluations.append(frame.evaluations)
        state.evaluations.append(image.evaluations + frame.evaluations
                                 + (coarse_image.evaluations if coarse_image else 0))

    def track_back(self, state: RunState, frames: range, bar) -> RunState:
        """``state`` with ``frames`` tracked into it from the last to the first; ``bar`` counts."""
        for t in frames[::-1]:
            self.track_frame(t, state, t - frames.step if t != frames[0] else None)
            bar.update()
        return state

    def _recovered(self, t: int, state: RunState, step: filters.StepResult,
                   posterior: FramePosterior, coarse: FramePosterior | None = None
                   ) -> filters.StepResult:
        """The step, or, where the subject or a limb is lost, the step again, partly restarted.

        :mod:`eetrack.inference.recovery`; appends the frame's disagreement to ``state.health``.
        """
        subject, model, config = self.subject, self.model, self.config
        triangulated = subject.joints[subject.row(t)]
        estimate = model.joints(step.estimate[None])[0]
        h = disagreement_mm(estimate, triangulated, config.recovery.min_joints)
        lost = h > config.recovery.lost_mm
        far = () if lost or not self.limbs_recover else far_limbs(
            estimate, triangulated, config.recovery.limb_mm)
        state.limb_misses, limbs = limbs_to_restart(state.limb_misses, far,
                                                    config.recovery.limb_frames)
        if lost or limbs:  # restart part of the filter (or of some limbs), eq. (2) again
            target, _ = complete_joints(subject.joints, subject.row(t), self.shape, estimate)
            step = self.filter_step(*reseed(state.particles, state.logw,
                                            model.initial_state(target),
                                            config.recovery.reseed_fraction, limbs),
                                    posterior, coarse)
            (state.recovered if lost else state.limbs_restarted).append(t)
        state.health.append(h)
        return step


def _track(sequence, config: TrackConfig, frames: range, progress: bool,
           subject: SubjectKeypoints | None, checkpoint: Checkpoint | None) -> TrackResult:
    """:func:`track` of at least two frames, with the subject's keypoints over them, if any."""
    cameras = sequence.cameras
    start = _start(sequence, config, frames, subject)
    t0, shape = start.frame, start.shape
    prior = None if config.prior == "none" else load_prior(config.prior)
    model = state_model(config, shape, sequence.fps, prior)
    x0 = model.initial_state(start.joints)

    with FeatureExtractor(sequence, config.features) as extractor:
        if config.features.foreground == "auto" and extractor.source is not None:
            extractor.choose_foreground(t0, _model_masks(model.joints(x0[None]), shape, cameras))
        rng = np.random.default_rng(config.seed)
        # the limb filters and their templates start at the measured pose, not at its projection
        # onto the pose model (a prior's subspace misses the limbs by centimetres)
        limbs = limb_loop(config, prior, shape, cameras, sequence.fps, rng, start.joints,
                          extractor.images(t0))
        loop = _FrameLoop(config, model, shape, cameras, extractor, rng, limbs, subject)
        first = model.joints(x0[None])[0]
        # pose_joints: the pose filter's own estimate (joints[-1] may be fused)
        state = RunState.at_start(x0, first, loop.particles)
        saved = checkpoint.load() if checkpoint is not None else None
        if saved is not None:  # resume: the state after the last saved frame
            state = RunState.from_checkpoint(saved, rng, limbs)
        k = frames.index(t0)  # forward from the start, then back from it to the first frame
        bar = tqdm(disable=not progress, initial=state.tracked, total=len(frames) - 1,
                   desc=f"tracking ({config.method})", unit="frame")
        for t in frames[k:][len(state.poses):]:
            loop.track_frame(t, state, t + frames.step if t + frames.step in frames else None)
            bar.update()
            if checkpoint is not None and checkpoint.due(state.tracked):
                checkpoint.save(state.to_checkpoint(rng, limbs))
        if k:
            state = state.after(loop.track_back(RunState.at_start(x0, first, loop.particles),
                                                frames[:k], bar))
        settle = (min(k + config.settle_frames, len(frames) - 1)  # 0: not tracked again
                  if config.method != "ee" and start.unsettled(subject) else 0)
        if settle > 0:  # eq. (2) again, over the frames before index settle
            bar.total += settle
            again = RunState.at_start(state.poses[settle], state.joints[settle], loop.particles)
            state = state.settled(loop.track_back(again, frames[:settle], bar), k, frames)
        bar.close()
        return TrackResult(frames=np.array(list(frames)), poses=np.array(state.poses),
                           joints=np.array(state.joints), seconds_per_frame=np.array(state.seconds),
                           evaluations_per_frame=np.array(state.evaluations),
                           limb_evaluations_per_frame=np.array(state.limb_evaluations), shape=shape,
                           foreground=extractor.source,
                           start={**start.report(), "settled_frames": int(settle)},
                           keypoints=None if subject is None else subject.report(),
                           health_mm=np.array(state.health) if loop.recover else None,
                           recovered_frames=state.recovered,
                           limb_restarted_frames=state.limbs_restarted,
                           threads=numba.get_num_threads(),
                           particles=loop.particles,
                           **limbs.result_fields())

