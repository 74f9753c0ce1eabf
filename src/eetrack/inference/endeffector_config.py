"""The configuration of ``ee``'s limb filters, in one section per component.

:class:`EndEffectorConfig` has three sections: the four particle filters
(:class:`LimbFilterConfig`), what weights their particles, eq. (10)
(:class:`LimbObservationConfig`), and the coupling of the limbs to the pose, eq. (5) and the
fusion (:class:`LimbCouplingConfig`).
In a configuration file they stay one flat ``[endeffectors]`` table with the same keys as ever
(:attr:`EndEffectorConfig.FLAT_SECTIONS`, read and written by :mod:`eetrack.config.configfile`),
so every earlier file still loads; ``EndEffectorConfig.flat(particles=30, fuse=False)`` builds
one from those keys.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import ClassVar

from eetrack.inference import filters

__all__ = ["EndEffectorConfig", "LimbCouplingConfig", "LimbFilterConfig",
           "LimbObservationConfig"]


def _check_positive(config, names: tuple[str, ...]) -> None:
    bad = [name for name in names if not getattr(config, name) > 0]
    if bad:
        raise ValueError(f"{', '.join(bad)} must be positive")


@dataclass(frozen=True)
class LimbFilterConfig:
    """The four limb particle filters.

    Attributes
    ----------
    particles : int
        Particles per limb filter (100).
    layers : int
        Annealing layers per frame (6); 1 is SIR with an adaptively tempered likelihood. On the
        synthetic walks 100 particles x 6 layers track better than 200 x 3 or 400 x 2.
    survival : float
        Target survival rate ``ESS / P`` of every layer, which sets the temperature of eq. (10)
        (0.5).
    resample : str
        Resampling scheme (:data:`eetrack.inference.filters.RESAMPLERS`).
    noise_scale : float
        Multiplies the standard deviations of the dynamics of eq. (9) (1.0).
    reseed_fraction : float
        Fraction of every limb filter's particles restarted each frame at the pose tracker's
        predicted limb (0.5; see :meth:`eetrack.inference.endeffectors.EndEffectorTracker._reseed`).
    swap_margin_m : float
        A left/right pair is swapped when the swapped assignment is nearer the prediction by
        more than this (0.05 m).
    trust_radius_m, trust_angle_rad : float
        The trust region of :func:`eetrack.inference.endeffectors.trust_region` around the pose
        tracker's predicted limb: proximal joint within 0.15 m, direction within 0.8 rad (46 deg).
    """

    particles: int = 100
    layers: int = 6
    survival: float = 0.5
    resample: str = "systematic"
    noise_scale: float = 1.0
    reseed_fraction: float = 0.5
    swap_margin_m: float = 0.05
    trust_radius_m: float = 0.15
    trust_angle_rad: float = 0.8

    def __post_init__(self):
        if self.particles < 2 or self.layers < 1:
            raise ValueError("particles must be >= 2 and layers >= 1")
        if not 0.0 < self.survival <= 1.0:
            raise ValueError(f"survival must be in (0, 1], got {self.survival}")
        if not 0.0 <= self.reseed_fraction < 1.0:
            raise ValueError(f"reseed_fraction must be in [0, 1), got {self.reseed_fraction}")
        if self.resample not in filters.RESAMPLERS:
            raise ValueError(f"unknown resampling scheme {self.resample!r}; choose one of "
                             f"{sorted(filters.RESAMPLERS)}")
        _check_positive(self, ("noise_scale", "trust_radius_m", "trust_angle_rad"))
        if self.swap_margin_m < 0:
            raise ValueError("swap_margin_m must be positive")


@dataclass(frozen=True)
class LimbObservationConfig:
    """What weights a limb filter's particles: ``E_i`` of eq. (10), plus keypoints.

    Attributes
    ----------
    alpha_a : float
        Weight of the appearance energy in eq. (10), in [0, 1] (0.5); used only when the tracker
        has an appearance model, otherwise the edge energy alone weights the particles.
    appearance_max : float
        Truncation of ``d_a``, also the energy of a particle whose patch is mostly outside the
        image or behind the camera (100; ``d_a`` is about 1 for a patch of the model, a few units
        for a limb at its place, tens to hundreds for background with a model trained on few
        patches).
    contour_density : float
        Outline samples of the limb relative to :func:`eetrack.geometry.projection.default_template`
        (2.0: 24 samples on a forearm, 32 on a shin).
    max_distance_px : float
        Truncation of the first term of eq. (4), model outline to image edges (15).
    edge_max_distance_px : float
        Truncation of the second term, image edges to model outline (10).
    edge_points : int
        Image edge points per limb and camera for the second term (40).
    band_px : float
        Image edges within this distance of the predicted outline can belong to a limb (12).
    keypoints : bool
        Where the sequence has 2D keypoints and the keypoint term is on, weight every limb's
        particles also by its two joints' detections, with the keypoint term's weight and
        residual (:meth:`eetrack.inference.endeffectors.EndEffectorTracker.log_likelihood`;
        True).
    """

    alpha_a: float = 0.5
    appearance_max: float = 100.0
    contour_density: float = 2.0
    max_distance_px: float = 15.0
    edge_max_distance_px: float = 10.0
    edge_points: int = 40
    band_px: float = 12.0
    keypoints: bool = True

    def __post_init__(self):
        if self.edge_points < 0:
            raise ValueError("edge_points must be >= 0")
        if not 0.0 <= self.alpha_a <= 1.0:
            raise ValueError(f"alpha_a must be in [0, 1], got {self.alpha_a}")
        _check_positive(self, ("appearance_max", "contour_density", "max_distance_px",
                               "edge_max_distance_px", "band_px"))


@dataclass(frozen=True)
class LimbCouplingConfig:
    """The limbs' estimate ``g`` and the pose: ``P(g | x)`` of eq. (5) and the fusion.

    Attributes
    ----------
    kinematic_sigma_p_m : float
        ``sigma_p`` of ``Sigma_g`` in eq. (5), proximal joint (0.03 m: the limb filters' error
        on synthetic walks with eigen-templates of another subject).
    kinematic_sigma_dir_rad : float
        ``sigma_dir`` of ``Sigma_g`` in eq. (5), limb direction (0.1 rad, about twice their
        direction error there).
    full_views : float
        With visibility weighting, a limb whose visibilities sum to this many views weighs fully
        in eq. (5) (2.0: the paper finds that a limb must be seen by at least two cameras).
    kinematic_gate : float
        Robust eq. (5): the Mahalanobis distance of a pose's limb to ``g`` is truncated at this
        many standard deviations, so that a limb filter that lost its limb cannot push the pose
        particles away from what the image shows (4.0).
    fuse : bool
        Return the pose filter's joints fused with the end-effectors
        (:mod:`eetrack.inference.fusion`) rather than the pose filter's estimate alone (True).
    fusion_sigma_pose_m : float
        The pose model's own error per joint in the fusion (0.08 m: the order of a K = 6 PCA
        prior's representation error at the elbows and wrists of a subject it has not seen).
    fusion_gate : float
        A limb further than this many RMS standard deviations per axis from the pose filter's is
        left out of the fusion (3.0).
    """

    kinematic_sigma_p_m: float = 0.03
    kinematic_sigma_dir_rad: float = 0.1
    full_views: float = 2.0
    kinematic_gate: float = 4.0
    fuse: bool = True
    fusion_sigma_pose_m: float = 0.08
    fusion_gate: float = 3.0

    def __post_init__(self):
        _check_positive(self, ("kinematic_sigma_p_m", "kinematic_sigma_dir_rad", "full_views",
                               "kinematic_gate", "fusion_sigma_pose_m", "fusion_gate"))


@dataclass(frozen=True)
class EndEffectorConfig:
    """The limb filters of ``ee`` (module docstring): three sections.

    Attributes
    ----------
    filters : LimbFilterConfig
    observation : LimbObservationConfig
    coupling : LimbCouplingConfig
    """

    #: sections whose keys a configuration file holds flat in this table (same keys as before
    #: the sections: earlier files load unchanged)
    FLAT_SECTIONS: ClassVar[tuple[str, ...]] = ("filters", "observation", "coupling")

    filters: LimbFilterConfig = field(default_factory=LimbFilterConfig)
    observation: LimbObservationConfig = field(default_factory=LimbObservationConfig)
    coupling: LimbCouplingConfig = field(default_factory=LimbCouplingConfig)

    @classmethod
    def flat(cls, **values) -> EndEffectorConfig:
        """The configuration of the flat keys of an ``[endeffectors]`` table (the rest default).

        Raises
        ------
        TypeError
            For a key of no section.
        """
        sections = {"filters": LimbFilterConfig, "observation": LimbObservationConfig,
                    "coupling": LimbCouplingConfig}
        owner = {f.name: name for name, section in sections.items() for f in fields(section)}
        unknown = sorted(set(values) - set(owner))
        if unknown:
            raise TypeError(f"unknown end-effector key(s) {unknown}; known: {sorted(owner)}")
        return cls(**{name: section(**{k: v for k, v in values.items() if owner[k] == name})
                      for name, section in sections.items()})
