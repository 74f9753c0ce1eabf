"""The tracking methods, in one place: the tracker, the command line and the benchmark read them.

- ``pf``: sequential importance resampling, the paper's "traditional particle filtering";
- ``apf``: the annealed particle filter (Deutscher et al.);
- ``ee``: the paper's method, the annealed pose filter weighted by ``P(z|x) P(g|x)`` with the
  end-effector estimate ``g`` of four limb filters (eq. 2).
"""

__all__ = ["ANNEALED", "DEFAULT_CONTOUR_DENSITY", "DEFAULT_PARTICLES", "KEYPOINT_PARTICLES",
           "METHODS"]

METHODS: tuple[str, ...] = ("pf", "apf", "ee")
#: the methods whose pose filter anneals
ANNEALED: tuple[str, ...] = ("apf", "ee")
#: default pose particles: every method spends 8000 particle weightings per frame (x cameras);
#: ``ee`` leaves 2400 of them to its limb filters (4 limbs x 100 particles x 6 layers)
DEFAULT_PARTICLES: dict[str, int] = {"pf": 8000, "apf": 800, "ee": 560}
#: default pose particles when 2D keypoints weight the particles (the keypoint term is on): the
#: keypoints narrow the posterior, and ``apf`` with 600 (and coarse layers,
#: ``TrackConfig.coarse_fraction``) tracked the comparison's renders as well as with 800
#: (docs/performance.md, "The particle budget"); ``pf`` and ``ee`` were not measured with fewer
#: and keep theirs
KEYPOINT_PARTICLES: dict[str, int] = {"pf": 8000, "apf": 600, "ee": 560}
#: default density of the pose filter's contour template (1: about 150 samples, 0.5: 74).
#: ``ee``'s pose filter is also guided by its limb filters (the end-effector term of eq. 2);
#: with half the samples to project, test for occlusion and score, it tracked the three CMU
#: walks of the paper's experiment as well (21.7 / 23.2 / 24.6 mm against 22.6 / 24.1 / 25.1 mm;
#: docs/performance.md). ``pf`` and ``apf`` keep the full template (with keypoints, ``apf`` at
#: half the samples was 8-13 mm worse on the 2-camera renders of docs/performance.md).
DEFAULT_CONTOUR_DENSITY: dict[str, float] = {"pf": 1.0, "apf": 1.0, "ee": 0.5}
