"""Eigen-templates of the end-effector limbs and the appearance energy ``d_a`` (section 3.2).

The paper represents the look of the lower limbs with eigen-templates (Moghaddam and Pentland,
"Probabilistic visual learning for object representation", PAMI 1997): image patches of a limb,
cut along its projection, rotated to one orientation and rescaled to one size, are reduced by PCA;
a new patch is scored by how far it is from the training patches in and from the principal
subspace. Left and right limbs share a model, so there are two limb types
(:data:`eetrack.geometry.limbs.LIMB_TYPES`): ``forearm`` (``l_forearm``, ``r_forearm``) and
``shin`` (``l_shin``, ``r_shin``).

Patches: :mod:`eetrack.observation.limbs.patches` cuts them along the projected limb, rotated to the
limb's axis, zero mean and unit norm.

Eigen-templates (:class:`EigenTemplate`, :func:`fit_eigen_template`). From N training patches
``x`` (D = h w values each): the mean ``mu``, the eigenvalues ``lambda_1 >= ... >= lambda_K`` and
orthonormal eigenvectors ``Phi`` (D, K) of the sample covariance (1 / (N - 1) normalisation),
computed by an SVD of the centred patches, K = 15 or at most N - 2. Moghaddam and Pentland's
estimate of the residual variance is the mean of the D - K discarded eigenvalues,
``rho = (trace - sum_{i <= K} lambda_i) / (D - K)``.

Appearance energy (:meth:`EigenTemplate.energy`). With ``y = Phi^T (x - mu)`` and the residual
``eps^2(x) = |x - mu|^2 - |y|^2``::

    d_a(x) = (DIFS + DFFS) / D = (sum_{i <= K} y_i^2 / lambda_i + eps^2(x) / rho) / D

the negative log-likelihood of M&P's two-part Gaussian density, up to a constant and a factor
2 / D. Dividing by D makes energies comparable between patch sizes: a patch drawn from the
Gaussian model scores 1 on average (DIFS ~ K, DFFS ~ D - K), a correctly placed limb in a new
image a few units, background and misplaced limbs more. That is the scale eq. (10) combines with
the edge energy (pixels).

Training data. The paper labels about 30 patches per limb type by hand; eetrack cuts them from
frames whose pose is known: :func:`appearance_from_frame` from the initial frame of a run, and
:mod:`eetrack.training.appearance` from sequences with ground truth.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from eetrack.geometry.body import BodyShape
from eetrack.geometry.cameras import Camera
from eetrack.geometry.limbs import LIMB_PART_INDEX, LIMB_TYPE_OF, LIMB_TYPES, limb_visibility
from eetrack.geometry.projection import project_parts
from eetrack.io.npzfile import read_npz, write_npz
from eetrack.linalg import principal_components
from eetrack.observation.limbs.patches import (
    PATCH_MARGIN,
    PATCH_SIZE,
    check_patch_size,
    grey_image,
    limb_patches,
)

__all__ = [
    "PATCH_MARGIN",
    "PATCH_SIZE",
    "AppearanceError",
    "AppearanceModel",
    "EigenTemplate",
    "appearance_from_frame",
    "fit_eigen_template",
    "grey_image",
    "limb_patches",
    "load_appearance",
    "save_appearance",
]

#: default minimum visibility ``A_ik / A_i0`` of a limb for a training patch
VISIBILITY_MIN = 0.8
#: default number of principal components (the paper's Fig. 3 shows 15)
N_COMPONENTS = 15
#: default number of training patches per limb type (the paper: about 30)
N_PATCHES = 40

FORMAT = "eetrack-appearance"
FORMAT_VERSION = 1
_TEMPLATE_ARRAYS = ("mean", "components", "eigenvalues", "sources")


class AppearanceError(ValueError):
    """Unusable appearance data or files; the message names the file and the problem."""


# ------------------------------------------------------------------------------ eigen-templates
@dataclass(frozen=True, eq=False)
class EigenTemplate:
    """The PCA model of one limb type's patches (Moghaddam and Pentland).

    Attributes
    ----------
    limb_type : str
        One of :data:`LIMB_TYPES`.
    size : (int, int)
        Patch ``(height, width)``; ``D = height * width``.
    mean : ndarray of shape (D,)
        Mean training patch.
    components : ndarray of shape (D, K)
        Orthonormal eigenvectors of the patch covariance, by decreasing eigenvalue.
    eigenvalues : ndarray of shape (K,)
        Their variances ``lambda_i``.
    rho : float
        Mean of the D - K discarded eigenvalues: the residual variance per dimension.
    n_training : int
        Number of training patches.
    margin : float
        Patch width over the limb's diameter, as cut for training.
    """

    limb_type: str
    size: tuple[int, int]
    mean: np.ndarray
    components: np.ndarray
    eigenvalues: np.ndarray
    rho: float
    n_training: int
    margin: float = PATCH_MARGIN

    def __post_init__(self):
        if self.limb_type not in LIMB_TYPES:
            raise ValueError(f"unknown limb type {self.limb_type!r}; known: {LIMB_TYPES}")
        size = check_patch_size(self.size)
        D = size[0] * size[1]
        mean = np.asarray(self.mean, dtype=np.float32)
        components = np.asarray(self.components, dtype=np.float32)
        eigenvalues = np.asarray(self.eigenvalues, dtype=np.float64)
        if mean.shape != (D,):
            raise ValueError(f"mean must have shape ({D},) for patches of {size}, got "
                             f"{mean.shape}")
        if components.ndim != 2 or components.shape[0] != D or not 1 <= components.shape[1] < D:
            raise ValueError(f"components must have shape ({D}, K) with 1 <= K < {D}, got "
                             f"{components.shape}")
        if eigenvalues.shape != components.shape[1:] or not np.all(eigenvalues > 0):
            raise ValueError(f"eigenvalues must be {components.shape[1]} positive numbers, got "
                             f"{eigenvalues}")
        if not (np.isfinite(self.rho) and self.rho > 0):
            raise ValueError(f"rho must be positive, got {self.rho}")
        for name, value in (("size", size), ("mean", mean), ("components", components),
                            ("eigenvalues", eigenvalues), ("rho", float(self.rho)),
                            ("n_training", int(self.n_training)),
                            ("margin", float(self.margin))):
            object.__setattr__(self, name, value)

    @property
    def D(self) -> int:
        """Patch dimension ``height * width``."""
        return self.mean.shape[0]

    @property
    def K(self) -> int:
        """Number of principal components."""
        return self.components.shape[1]

    def patches(self, image: np.ndarray, proximal: np.ndarray, distal: np.ndarray,
                radius_px: np.ndarray) -> np.ndarray:
        """:func:`limb_patches` with this template's size and margin, ndarray of shape (N, D)."""
        return limb_patches(image, proximal, distal, radius_px, self.size, self.margin)

    def _centred(self, patches) -> np.ndarray:
        x = np.asarray(patches, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != self.D:
            raise ValueError(f"{self.limb_type} patches must have shape (N, {self.D}), got "
                             f"{x.shape}")
        return x - self.mean

    def project(self, patches: np.ndarray) -> np.ndarray:
        """Principal-component coefficients ``y = Phi^T (x - mu)``.

        Parameters
        ----------
        patches : ndarray of shape (N, D)

        Returns
        -------
        ndarray of shape (N, K)
        """
        return self._centred(patches) @ self.components

    def distances(self, patches: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance in and distance from feature space.

        Parameters
        ----------
        patches : ndarray of shape (N, D)

        Returns
        -------
        difs : ndarray of shape (N,)
            ``sum_i y_i^2 / lambda_i`` (Mahalanobis distance in the principal subspace).
        dffs : ndarray of shape (N,)
            ``eps^2(x) / rho`` (residual energy outside it over the residual variance).
        """
        return self._distances(self._centred(patches))

    def _distances(self, xc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`distances` of centred patches, overwritten by their residuals.

        Parameters
        ----------
        xc : ndarray of shape (N, D) float32, C-contiguous
            ``x - mu``; holds the residual ``x - mu - Phi y`` afterwards.

        Returns
        -------
        difs, dffs : ndarray of shape (N,)
        """
        y = xc @ self.components
        np.subtract(xc, y @ self.components.T, out=xc)
        difs = (y.astype(np.float64) ** 2 / self.eigenvalues).sum(axis=1)
        dffs = np.einsum("nd,nd->n", xc, xc).astype(np.float64) / self.rho
        return difs, dffs

    def energy(self, patches: np.ndarray) -> np.ndarray:
        """Appearance energy ``d_a = (DIFS + DFFS) / D`` (about 1 for patches of the model).

        The reference; the limb filters score raw patches with
        :func:`eetrack.observation.limbs.patch_energy.raw_patch_energies`, the same up to rounding.

        Parameters
        ----------
        patches : ndarray of shape (N, D)
            From :func:`limb_patches` with this template's size and margin.

        Returns
        -------
        ndarray of shape (N,)
        """
        difs, dffs = self._distances(self._centred(patches))
        return (difs + dffs) / self.D


def fit_eigen_template(patches: np.ndarray, limb_type: str,
                       size: tuple[int, int] = PATCH_SIZE, components: int = N_COMPONENTS,
                       margin: float = PATCH_MARGIN) -> EigenTemplate:
    """PCA of training patches by SVD.

    Parameters
    ----------
    patches : ndarray of shape (N, D)
        Training patches of one limb type (:func:`limb_patches`), N >= 3.
    limb_type : str
    size : (int, int)
        Patch ``(height, width)`` with ``height * width == D``.
    components : int
        Number of principal components K; fewer (N - 2) when there are few patches, so that
        some variance is left for ``rho``.
    margin : float
        The margin the patches were cut with (kept with the template).

    Returns
    -------
    EigenTemplate
    """
    h, w = check_patch_size(size)
    x = np.asarray(patches, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != h * w:
        raise ValueError(f"patches must have shape (N, {h * w}) for size {size}, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("patches contain non-finite values")
    N, D = x.shape
    if N < 3:
        raise ValueError(f"{limb_type}: need at least 3 training patches, got {N}")
    if components < 1:
        raise ValueError(f"components must be at least 1, got {components}")
    K = min(int(components), N - 2, D - 1)
    mean, phi, variance = principal_components(x)  # variance: the sample covariance's eigenvalues
    phi = phi[:, :K]
    total = variance.sum()
    floor = 1e-12 * max(total, np.finfo(np.float64).tiny)
    rho = (total - variance[:K].sum()) / (D - K)  # mean of the D - K discarded eigenvalues
    return EigenTemplate(limb_type, (h, w), mean, phi, np.maximum(variance[:K], floor),
                         max(rho, floor), N, margin)


# ------------------------------------------------------------------------------------ the model
@dataclass(frozen=True, eq=False)
class AppearanceModel(Mapping):
    """The eigen-templates of the limb types, a read-only mapping ``limb type -> template``.

    Attributes
    ----------
    templates : dict of str to EigenTemplate
    sequences : tuple of str
        The training sequence folders.
    sources : dict of str to ndarray of shape (N, 4) int
        Per limb type, where every training patch came from: sequence index (into
        ``sequences``), frame, camera index and part index
        (:data:`eetrack.geometry.body.PART_NAMES`).
    """

    templates: dict[str, EigenTemplate]
    sequences: tuple[str, ...] = ()
    sources: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self):
        if not self.templates:
            raise ValueError("an appearance model needs at least one eigen-template")
        for key, template in self.templates.items():
            if key != template.limb_type:
                raise ValueError(f"template of {template.limb_type!r} stored as {key!r}")
        sources = {t: np.asarray(self.sources.get(t, np.zeros((0, 4))), dtype=np.int64)
                   .reshape(-1, 4) for t in self.templates}
        object.__setattr__(self, "templates", dict(self.templates))
        object.__setattr__(self, "sequences", tuple(str(s) for s in self.sequences))
        object.__setattr__(self, "sources", sources)

    def __getitem__(self, limb_type: str) -> EigenTemplate:
        if limb_type not in self.templates:
            raise KeyError(f"no eigen-template for {limb_type!r} (have {list(self.templates)})")
        return self.templates[limb_type]

    def __iter__(self) -> Iterator[str]:
        return iter(self.templates)

    def __len__(self) -> int:
        return len(self.templates)


def save_appearance(model: AppearanceModel, path) -> Path:
    """Write an appearance model as one ``.npz`` (arrays plus JSON metadata).

    Returns
    -------
    Path
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {"format": FORMAT, "version": FORMAT_VERSION, "limb_types": list(model),
            "sequences": list(model.sequences),
            "templates": {t: {"size": list(m.size), "K": m.K, "rho": m.rho,
                              "n_training": m.n_training, "margin": m.margin}
                          for t, m in model.items()}}
    arrays = {}
    for t, m in model.items():
        arrays.update({f"{t}__mean": m.mean, f"{t}__components": m.components,
                       f"{t}__eigenvalues": m.eigenvalues, f"{t}__sources": model.sources[t]})
    return write_npz(path, meta, arrays)


def load_appearance(path) -> AppearanceModel:
    """Read a model written by :func:`save_appearance`.

    Raises
    ------
    AppearanceError
        If the file is missing, not an ``.npz``, or lacks or has malformed arrays or metadata.
    """
    meta, arrays = read_npz(path, AppearanceError, "appearance model")
    try:
        if meta.get("format") != FORMAT:
            raise ValueError(f"format is not {FORMAT!r}")
        if meta.get("version") != FORMAT_VERSION:
            raise ValueError(f"unsupported version {meta.get('version')!r}")
        missing = [f"{t}__{a}" for t in meta["limb_types"] for a in _TEMPLATE_ARRAYS
                   if f"{t}__{a}" not in arrays]
        if missing:
            raise ValueError(f"missing arrays {missing}")
        templates = {}
        for t in meta["limb_types"]:
            info = meta["templates"][t]
            templates[t] = EigenTemplate(
                t, tuple(info["size"]), arrays[f"{t}__mean"], arrays[f"{t}__components"],
                arrays[f"{t}__eigenvalues"], float(info["rho"]), int(info["n_training"]),
                float(info["margin"]))
            if templates[t].K != info["K"]:
                raise ValueError(f"{t}: metadata says K = {info['K']} but the components have "
                                 f"{templates[t].K} columns")
        return AppearanceModel(templates, tuple(meta["sequences"]),
                               {t: arrays[f"{t}__sources"] for t in templates})
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise AppearanceError(f"{path}: malformed appearance model: {err}") from None


# --------------------------------------------------------------------- the initial frame
def appearance_from_frame(images: list[np.ndarray], joints: np.ndarray, shape: BodyShape,
                          cameras: list[Camera], rng: np.random.Generator, copies: int = 12,
                          jitter_px: float = 1.5, visibility_min: float = 0.5,
                          components: int = 8) -> AppearanceModel:
    """Eigen-templates learned from one frame of known pose (the initial frame of ``ee``).

    eetrack replaces the paper's hand-labelled patches by patches cut at a known pose. When no
    trained model is given, the initial frame (ground truth, the HumanEva protocol) is the only
    one: every limb seen with visibility ``>= visibility_min`` gives ``copies`` patches whose
    projected ends are jittered by ``jitter_px`` (and radius by 5 %), so that the PCA learns the
    small misplacements a tracked limb will show.

    Parameters
    ----------
    images : list of C ndarrays of shape (H, W, 3)
    joints : ndarray of shape (15, 3)
        The known pose.

    Returns
    -------
    AppearanceModel
    """
    proj = project_parts(joints[None], shape.radii_array(), cameras)
    visibility = limb_visibility(joints, shape, cameras)
    patches: dict[str, list[np.ndarray]] = {kind: [] for kind in LIMB_TYPE_OF}
    for c, image in enumerate(images):
        grey = grey_image(image)
        for i, s in enumerate(LIMB_PART_INDEX):
            if visibility[i, c] < visibility_min:
                continue
            ends = proj.centres[0, c, s] + rng.normal(0.0, jitter_px, (copies, 2, 2))
            rho = proj.radius_px[0, c, s].max() * (1.0 + rng.normal(0.0, 0.05, copies))
            patches[LIMB_TYPE_OF[i]].append(limb_patches(grey, ends[:, 0], ends[:, 1], rho))
    missing = [kind for kind, found in patches.items() if not found]
    if missing:
        raise ValueError(f"no camera sees a {' or '.join(missing)} well enough (visibility >= "
                         f"{visibility_min}) in the initial frame to learn its appearance")
    templates = {}
    for kind, found in patches.items():
        stack = np.concatenate(found)
        templates[kind] = fit_eigen_template(stack, kind,
                                             components=min(components, len(stack) - 2))
    return AppearanceModel(templates)
