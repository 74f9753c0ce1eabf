"""Training the eigen-templates of the end-effector limbs from sequences with ground truth.

The paper labels about 30 patches per limb type by hand; eetrack cuts them from frames whose pose
is known (ground truth), in the cameras where the limb is mostly unoccluded: visibility
``v = A_ik / A_i0 >= 0.8`` (the ratio of Fig. 4, :func:`eetrack.geometry.limbs.limb_visibility`).
:func:`collect_patches` cuts them, :func:`train_appearance` fits and saves the model
(:mod:`eetrack.observation.limbs.appearance`, ``eetrack train-appearance``) and
:func:`save_eigen_figure` draws the paper's Fig. 3.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from eetrack.geometry.body import BodyShape
from eetrack.geometry.limbs import LIMB_PARENT_INDEX, LIMB_PART_INDEX, LIMB_TYPE_OF, LIMB_TYPES
from eetrack.geometry.projection import project_parts, visible_fraction
from eetrack.io.safe_write import atomic_path, check_not_input, check_target
from eetrack.io.sequence import SequenceFolder, body_shape_for
from eetrack.observation.limbs.appearance import (
    N_COMPONENTS,
    N_PATCHES,
    PATCH_MARGIN,
    PATCH_SIZE,
    VISIBILITY_MIN,
    AppearanceError,
    AppearanceModel,
    check_patch_size,
    fit_eigen_template,
    grey_image,
    limb_patches,
    save_appearance,
)

__all__ = ["collect_patches", "save_eigen_figure", "train_appearance"]


def collect_patches(sequence: SequenceFolder, frames: Iterable[int], shape: BodyShape,
                    visibility_min: float = VISIBILITY_MIN, size: tuple[int, int] = PATCH_SIZE,
                    margin: float = PATCH_MARGIN, max_patches: int | None = None,
                    return_sources: bool = False):
    """Training patches of the limb types, cut at the ground-truth pose.

    For every frame (in the given order) with valid ground truth, the ground-truth cones are
    projected into every camera; every end-effector limb with visibility ``A_ik / A_i0 >=
    visibility_min`` (module docstring) gives one patch.

    Parameters
    ----------
    sequence : SequenceFolder
        With ground truth.
    frames : iterable of int
        Frame indices; frames without valid ground truth are skipped.
    shape : BodyShape
        The subject's cone radii (e.g. :func:`eetrack.io.sequence.body_shape_for`).
    visibility_min : float
    size : (int, int)
        Patch ``(height, width)``.
    margin : float
    max_patches : int, optional
        Stop once every limb type has this many patches, and keep the first ``max_patches``.
    return_sources : bool
        Also return where every patch came from.

    Returns
    -------
    patches : dict of str to ndarray of shape (N, height * width)
        Per limb type of :data:`LIMB_TYPES`.
    sources : dict of str to ndarray of shape (N, 3) int, only with ``return_sources``
        Frame, camera index and part index of every patch.
    """
    gt = sequence.groundtruth
    if gt is None:
        raise AppearanceError(f"{sequence.path}: no ground truth (groundtruth.npz) to cut "
                              f"training patches at")
    h, w = check_patch_size(size)
    radius_m = shape.radii_array()
    parts = list(zip(LIMB_PART_INDEX.tolist(), LIMB_PARENT_INDEX.tolist(), LIMB_TYPE_OF,
                     strict=True))
    patches: dict[str, list] = {t: [] for t in LIMB_TYPES}
    sources: dict[str, list] = {t: [] for t in LIMB_TYPES}
    for t in frames:
        t = int(t)
        if not 0 <= t < sequence.n_frames:
            raise IndexError(f"{sequence.path}: frame {t} out of range 0..{sequence.n_frames - 1}")
        if max_patches is not None and all(len(v) >= max_patches for v in patches.values()):
            break
        if not gt.valid[t]:
            continue
        proj = project_parts(gt.joints[t][None], radius_m, sequence.cameras)
        for c, cam in enumerate(sequence.cameras):
            seen = [(s, kind) for s, parent, kind in parts
                    if visible_fraction(proj, c, s, parent, cam.size) >= visibility_min]
            if not seen:
                continue
            grey = grey_image(sequence.image(t, c))
            idx = [s for s, _ in seen]
            cut = limb_patches(grey, proj.centres[0, c, idx, 0], proj.centres[0, c, idx, 1],
                               proj.radius_px[0, c, idx].max(axis=1), (h, w), margin)
            for (s, kind), patch in zip(seen, cut, strict=True):
                patches[kind].append(patch)
                sources[kind].append((t, c, s))
    out = {k: np.array(v[:max_patches], dtype=np.float32).reshape(-1, h * w)
           for k, v in patches.items()}
    if return_sources:
        return out, {k: np.array(v[:max_patches], dtype=np.int64).reshape(-1, 3)
                     for k, v in sources.items()}
    return out


def _spread_order(n: int) -> np.ndarray:
    """A permutation of ``range(n)`` whose every prefix is spread evenly (van der Corput)."""
    bits = max(1, (n - 1).bit_length())
    keys = [int(f"{i:0{bits}b}"[::-1], 2) for i in range(n)]
    return np.argsort(keys, kind="stable")


def _sequence_patches(path: Path, frames: list[int] | slice | None, quota: int | None,
                      visibility_min: float, size: tuple[int, int], margin: float
                      ) -> tuple[dict, dict]:
    """One sequence's training patches (:func:`train_appearance`) and where they come from.

    The candidate ``frames`` (default all) with valid ground truth, in an evenly spread order,
    until ``quota`` patches per limb type; as :func:`collect_patches` with
    ``return_sources=True``.

    Raises
    ------
    AppearanceError
        No valid ground truth, or frames outside the sequence.
    """
    with SequenceFolder.open(path) as seq:
        gt = seq.groundtruth
        if gt is None or not gt.valid.any():
            raise AppearanceError(f"{path}: no valid ground truth to train appearance on")
        candidates = (np.arange(seq.n_frames)[frames or slice(None)]
                      if frames is None or isinstance(frames, slice)
                      else np.asarray(frames, dtype=np.int64))
        bad = candidates[(candidates < 0) | (candidates >= seq.n_frames)]
        if bad.size:
            raise AppearanceError(f"{path}: frames {bad.tolist()} out of range "
                                  f"0..{seq.n_frames - 1}")
        candidates = candidates[gt.valid[candidates]]
        return collect_patches(
            seq, candidates[_spread_order(len(candidates))],
            body_shape_for(seq, gt.joints[gt.valid]), visibility_min, size, margin,
            max_patches=quota, return_sources=True)


def _report(model: AppearanceModel, size: tuple[int, int], margin: float, visibility_min: float,
            out) -> str:
    """:func:`train_appearance`'s few lines: patches, components, explained variance."""
    lines = [f"appearance model from {len(model.sequences)} sequence(s), patches "
             f"{size[0]}x{size[1]} px, margin {margin}, visibility >= {visibility_min}"]
    for t, m in model.items():
        src = model.sources[t]
        explained = m.eigenvalues.sum() / (m.eigenvalues.sum() + (m.D - m.K) * m.rho)
        lines.append(f"  {t}: {m.n_training} patches from {len(np.unique(src[:, :2], axis=0))} "
                     f"frames (frames {src[:, 1].min()}-{src[:, 1].max()}), K = {m.K} components "
                     f"explain {100 * explained:.1f}% of the variance, rho = {m.rho:.3g}")
    lines.append(f"saved to {out}")
    return "\n".join(lines)


def train_appearance(sequence_paths: Iterable, out,
                     frames: Iterable[int] | slice | None = None,
                     n_patches: int | None = N_PATCHES, components: int = N_COMPONENTS,
                     size: tuple[int, int] = PATCH_SIZE, margin: float = PATCH_MARGIN,
                     visibility_min: float = VISIBILITY_MIN) -> tuple[AppearanceModel, str]:
    """Learn the eigen-templates from sequences with ground truth and save them.

    The candidate frames of every sequence (``frames``, default all with valid ground truth)
    are visited in an evenly spread order (first, middle, quarters, ...) until every limb type
    has its share of ``n_patches`` (split evenly between the sequences), so that the patches
    cover the motion.

    Parameters
    ----------
    sequence_paths : iterable of str or Path
        Sequence folders with ``groundtruth.npz``.
    out : str or Path
        The ``.npz`` to write (:func:`save_appearance`).
    frames : iterable of int or slice, optional
        Candidate frames, the same for every sequence; a slice of each sequence's frames
        (``--frames A:B``, :func:`eetrack.cli.arguments.frame_slice`).
    n_patches : int or None
        Training patches per limb type; None: every visible limb of every candidate frame.
    components : int
        Principal components per limb type (:func:`fit_eigen_template`).
    size : (int, int)
        Patch ``(height, width)``.
    margin : float
    visibility_min : float

    Returns
    -------
    model : AppearanceModel
    report : str
        A few lines: patches, components and explained variance per limb type.
    """
    paths = [Path(p) for p in sequence_paths]
    if not paths:
        raise ValueError("train_appearance: no sequences given")
    check_target(out)  # before the work: no link written through, a name that fits
    check_not_input(out, paths)
    if n_patches is not None and n_patches < 3:
        raise ValueError(f"n_patches must be at least 3, got {n_patches}")
    quotas = ([len(q) for q in np.array_split(np.arange(n_patches), len(paths))]
              if n_patches is not None else [None] * len(paths))
    frames = None if frames is None or isinstance(frames, slice) else [int(t) for t in frames]
    patches: dict[str, list] = {t: [] for t in LIMB_TYPES}
    sources: dict[str, list] = {t: [] for t in LIMB_TYPES}
    for i, (path, quota) in enumerate(zip(paths, quotas, strict=True)):
        cut, where = _sequence_patches(path, frames, quota, visibility_min, size, margin)
        for t in LIMB_TYPES:
            patches[t].append(cut[t])
            sources[t].append(np.column_stack([np.full(len(where[t]), i), where[t]]))
    templates = {}
    for t in LIMB_TYPES:
        x = np.concatenate(patches[t])
        if len(x) < 3:
            raise AppearanceError(
                f"{t}: only {len(x)} patches with visibility >= {visibility_min} in "
                f"{', '.join(map(str, paths))}; give more frames or lower visibility_min")
        templates[t] = fit_eigen_template(x, t, size, components, margin)
    model = AppearanceModel(templates, tuple(str(p) for p in paths),
                            {t: np.concatenate(sources[t]) for t in LIMB_TYPES})
    save_appearance(model, out)
    return model, _report(model, size, margin, visibility_min, out)


def save_eigen_figure(model: AppearanceModel, path, n_components: int = N_COMPONENTS,
                      dpi: int = 100) -> Path:
    """The paper's Fig. 3: per limb type the mean patch and the first principal components.

    One row per limb type; components are shown on a grey scale symmetric about zero.

    Parameters
    ----------
    model : AppearanceModel
    path : str or Path
        PNG to write (parent folders are created).
    n_components : int
        At most this many components per limb type.
    dpi : int

    Returns
    -------
    Path
    """
    n_cols = 1 + max(min(n_components, m.K) for m in model.values())
    aspect = max(m.size[0] / m.size[1] for m in model.values())
    fig = Figure(figsize=(0.6 * n_cols + 0.6, len(model) * (0.6 * aspect + 0.45) + 0.3),
                 dpi=dpi, layout="constrained")
    axes = fig.subplots(len(model), n_cols, squeeze=False)
    for row, (t, m) in zip(axes, model.items(), strict=True):
        k = min(n_components, m.K)
        images = [m.mean] + [m.components[:, i] for i in range(k)]
        for j, ax in enumerate(row):
            ax.set_xticks([])
            ax.set_yticks([])
            if j > k:
                ax.set_axis_off()
                continue
            img = images[j].reshape(m.size)
            if j == 0:
                ax.imshow(img, cmap="gray", interpolation="nearest")
                ax.set_title("mean", fontsize=8)
                ax.set_ylabel(f"{t}\n(N = {m.n_training})", fontsize=8)
            else:
                lim = float(np.abs(img).max()) or 1.0
                ax.imshow(img, cmap="gray", vmin=-lim, vmax=lim, interpolation="nearest")
                ax.set_title(str(j), fontsize=8)
    fig.suptitle("Eigen-templates: mean patch and principal components", fontsize=9)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        FigureCanvasAgg(fig).print_png(str(tmp))
    return path
