"""The tracking methods, in one place: the tracker, the command line and the benchmark read them.

- ``pf``: sequential importance resampling, the paper's "traditional particle filtering";
- ``apf``: the annealed particle filter (Deutscher et al.);
- ``ee``: the paper's method, the annealed pose filter weighted by ``P(z|x) P(g|x)`` with the
  end-effector estimate ``g`` of four limb filters (eq. 2).
"""

__all__ = ["ANNEALED", "DEFAULT_PARTICLES", "METHODS"]

METHODS: tuple[str, ...] = ("pf", "apf", "ee")
#: the methods whose pose filter anneals
ANNEALED: tuple[str, ...] = ("apf", "ee")
#: default pose particles: every method spends 8000 particle weightings per frame (x cameras);
#: ``ee`` leaves 2400 of them to its limb filters (4 limbs x 100 particles x 6 layers)
DEFAULT_PARTICLES: dict[str, int] = {"pf": 8000, "apf": 800, "ee": 560}
