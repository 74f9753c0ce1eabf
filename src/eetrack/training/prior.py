"""Training motion priors: the library side of ``eetrack train-prior`` and the demo's prior.

``train-prior`` reads mocap files (:func:`eetrack.mocap.joints.load_mocap`), cuts each clip at
discontinuities (:func:`eetrack.mocap.joints.split_at_jumps`, such as the T-pose frame some
converters put before the motion: the differences across a cut would corrupt the learned
dynamics), chooses the body to retarget to and fits the prior of
:mod:`eetrack.motion.prior`.

A body file is TOML::

    [body]
    stature_m = 1.78                 # optional: scales the reference lengths and the radii
    [body.lengths]                   # optional, metres: any of eetrack.geometry.body.LENGTH_NAMES
    torso = 0.52
    [body.radii]                     # optional, metres: part = [proximal, distal]
    torso = [0.14, 0.15]

Lengths it does not give are the reference lengths of :mod:`eetrack.geometry.body` scaled to the
stature.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from eetrack.geometry.body import REFERENCE_STATURE_M, BodyShape, forward_kinematics
from eetrack.io.safe_write import check_not_input, check_target
from eetrack.mocap.joints import load_mocap, split_at_jumps
from eetrack.motion.prior import MotionPrior, fit_prior, save_prior
from eetrack.synthetic.gait import GaitParameters, walking_poses

__all__ = [
    "prior_report",
    "procedural_prior",
    "read_body_file",
    "train_prior",
]

def read_body_file(path) -> BodyShape:
    """A body from a TOML file (format in the module docstring).

    Raises
    ------
    ValueError
        Naming the file, if it is not TOML, has unknown keys or invalid values.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: cannot read the body file: {err}") from None
    body = data.get("body")
    if set(data) != {"body"} or not isinstance(body, dict):
        raise ValueError(f"{path}: a body file has one table [body], found {sorted(data)}")
    unknown = set(body) - {"stature_m", "lengths", "radii"}
    if unknown:
        raise ValueError(f"{path}: unknown keys {sorted(unknown)} in [body] "
                         "(known: stature_m, lengths, radii)")
    try:
        reference = BodyShape()
        stature = float(body.get("stature_m", reference.stature_m))
        base = {k: v * stature / reference.stature_m for k, v in reference.lengths.items()}
        lengths = {**base, **{k: float(v) for k, v in body.get("lengths", {}).items()}}
        if "stature_m" not in body:
            stature = BodyShape(lengths=lengths).stature_m
        scale = stature / REFERENCE_STATURE_M
        radii = {p: (r0 * scale, r1 * scale) for p, (r0, r1) in reference.radii.items()}
        radii.update({k: tuple(v) for k, v in body.get("radii", {}).items()})
        return BodyShape(lengths=lengths, radii=radii)
    except (TypeError, ValueError, AttributeError) as err:
        raise ValueError(f"{path}: invalid body: {err}") from None


def _body_from_sequence(path: Path) -> BodyShape:
    from eetrack.io.sequence import SequenceFolder, body_shape_for

    with SequenceFolder.open(path) as seq:
        gt = seq.groundtruth
        if gt is None or not gt.valid.any():
            raise ValueError(f"{path}: no valid ground truth (groundtruth.npz) to measure the "
                             "body on; give a body TOML file instead")
        return body_shape_for(seq, gt.joints[int(np.argmax(gt.valid))])


def _subject_body(body, first_clip: np.ndarray) -> tuple[BodyShape, str]:
    """The body to retarget to, and where it came from."""
    if body is None:
        return BodyShape.from_joints(first_clip), "the first mocap clip (median lengths)"
    path = Path(body)
    if path.is_dir():
        return _body_from_sequence(path), f"the ground truth of {path}"
    if path.is_file():
        return read_body_file(path), str(path)
    raise ValueError(f"--body {path}: neither a sequence folder nor a body TOML file")


def prior_report(prior: MotionPrior) -> str:
    """Explained variance per component and the learned per-frame standard deviations.

    Parameters
    ----------
    prior : MotionPrior

    Returns
    -------
    str
        Several lines of text.
    """
    ratio = prior.explained_variance_ratio
    lines = [f"motion prior: K = {prior.K}, {prior.fps:g} fps, {prior.n_frames} training frames",
             "component  explained  cumulative"]
    lines += [f"{k + 1:9d}  {100 * v:8.2f} %  {100 * c:8.2f} %"
              for k, (v, c) in enumerate(zip(ratio, np.cumsum(ratio), strict=True))]
    lines.append(f"the {prior.K} components explain {100 * prior.explained_variance_total:.2f} % "
                 "of the variance")

    def std(S, factor):
        return "  ".join(f"{v:.3g}" for v in factor * np.sqrt(np.diag(S)))

    lines += [
        f"learned standard deviations per frame at {prior.fps:g} fps (eq. 8):",
        f"  r  (mm/frame; forward, left, up):  {std(prior.sigma_r, 1000.0)}",
        f"  o  (deg/frame; roll, pitch, yaw):  {std(prior.sigma_o, np.rad2deg(1.0))}",
        f"  y~ (mm/frame; components 1..{prior.K}):  {std(prior.sigma_y, 1000.0)}",
    ]
    return "\n".join(lines)


def train_prior(mocap_paths, out, components: int = 6, fps: float | None = None, body=None,
                joint_map=None) -> tuple[MotionPrior, str]:
    """Train a motion prior from mocap files and save it.

    Parameters
    ----------
    mocap_paths : sequence of str or Path
        BVH files.
    out : str or Path
        The prior ``.npz`` to write.
    components : int
        K.
    fps : float, optional
        Frame rate of the prior (the mocap is resampled); by default the files' (which must agree).
    body : str or Path, optional
        A sequence folder (the body is measured on its first valid ground-truth frame, with its
        ``sequence.toml [body]``) or a body TOML file; by default the first clip's own body.
    joint_map : str or Path, optional
        A joint map TOML file (:mod:`eetrack.mocap.joints`).

    Returns
    -------
    prior : MotionPrior
    report : str
        What :func:`prior_report` prints, plus the inputs, cuts and output path.
    """
    paths = [Path(p) for p in mocap_paths]
    if not paths:
        raise ValueError("train-prior needs at least one mocap file")
    check_target(out)  # before the work: no link written through, a name that fits
    check_not_input(out, [*paths, body, joint_map])
    clips, sources, notes = [], [], []
    for path in paths:
        clip = load_mocap(path, joint_map=joint_map)
        pieces = split_at_jumps(clip.joints, clip.fps)
        kept = sum(p.shape[0] for p in pieces)
        if kept < clip.n_frames or len(pieces) > 1:
            notes.append(f"  {path.name}: {clip.n_frames - kept} of {clip.n_frames} frames dropped "
                         f"at discontinuities, {len(pieces)} piece(s) kept")
        clips += [(p, clip.fps) for p in pieces]
        sources.append(str(path))
    if not clips:
        raise ValueError("no mocap clip has 2 consecutive frames without a discontinuity")
    shape, where = _subject_body(body, clips[0][0])
    prior = fit_prior(clips, shape, components, fps, sources=sources)
    save_prior(prior, out)
    header = [f"{len(paths)} mocap file(s), {len(clips)} clip(s); body from {where} "
              f"(stature {shape.stature_m:.2f} m)", *notes]
    return prior, "\n".join([*header, prior_report(prior), f"saved {out}"])


def procedural_prior(shape: BodyShape, fps: float, components: int = 6,
                     seeds=range(100, 108), n_frames: int = 600) -> MotionPrior:
    """A prior trained on procedural gaits (:mod:`eetrack.synthetic.gait`), no data files needed.

    Parameters
    ----------
    shape : BodyShape
        The body to retarget the gaits to.
    fps : float
        Frame rate of the gaits and of the prior.
    components : int
    seeds : iterable of int
        One random walker (:meth:`GaitParameters.random`) per seed; the demo renders seed 0.
    n_frames : int
        Frames per gait.

    Returns
    -------
    MotionPrior
    """
    clips, sources = [], []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        poses, gait_shape = walking_poses(GaitParameters.random(rng), n_frames, fps, rng)
        clips.append((forward_kinematics(poses, gait_shape), fps))
        sources.append(f"procedural gait, seed {seed}")
    return fit_prior(clips, shape, components, fps, sources=sources)
