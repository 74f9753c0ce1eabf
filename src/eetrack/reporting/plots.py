"""Figures of tracking errors: per-joint error bars and the error over time, as PNG files.

The figures are drawn with Matplotlib's object-oriented API on an Agg canvas
(:class:`matplotlib.figure.Figure` + :class:`~matplotlib.backends.backend_agg.FigureCanvasAgg`),
so no pyplot state or global backend is touched and they work without a display.

- :func:`per_joint_error_bars`: the paper's Fig. 5, the mean 3D error of every joint (one bar
  group per joint, one bar per method).
- :func:`error_over_time`: the mean joint error of every frame, per method, with an optional
  "lost" threshold.
- :func:`skeleton_3d_image`: a 3D view of one frame's skeletons as an image (the overlays'
  otherwise empty tile).

The cone model drawn on the frames is in :mod:`eetrack.reporting.overlays`.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib as mpl
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from eetrack.geometry.body import JOINT_NAMES
from eetrack.io.safe_write import atomic_path
from eetrack.shapes import check_shape

__all__ = ["error_over_time", "per_joint_error_bars", "skeleton_3d_image"]


def _save_figure(fig: Figure, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        FigureCanvasAgg(fig).print_png(str(tmp))
    return path


def _method_colors(n: int) -> list:
    cmap = mpl.colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def _finite_mean(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else float("nan")


def per_joint_error_bars(errors_mm: Mapping[str, Mapping[str, float]] | Mapping[str, float],
                         path, title: str | None = None, figsize: tuple[float, float] = (10, 4.5),
                         dpi: int = 100) -> Path:
    """Bar chart of the mean 3D error per joint (the paper's Fig. 5, "Averaged joint error").

    Parameters
    ----------
    errors_mm : dict of str to float, or dict of str to (dict of str to float)
        Mean error (millimetres) per joint name of :data:`eetrack.geometry.body.JOINT_NAMES`, or one
        such dict per method (drawn as grouped bars). Joints left out (or NaN) get no bar.
    path : str or Path
        PNG file to write (parent folders are created).
    title : str, optional
        Default ``"Averaged joint error"``.
    figsize : (float, float)
        Inches; the PNG is ``round(figsize * dpi)`` pixels.
    dpi : int

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ValueError
        On no methods, a joint name not in ``JOINT_NAMES``, a negative error, or a mix of
        per-method dicts and numbers.
    """
    if not errors_mm:
        raise ValueError("per_joint_error_bars: no errors given")
    nested = [isinstance(v, Mapping) for v in errors_mm.values()]
    if any(nested) and not all(nested):
        raise ValueError("per_joint_error_bars: errors_mm must map joints to numbers or methods "
                         "to {joint: mm} dicts, not a mix of both")
    methods = dict(errors_mm) if all(nested) else {None: errors_mm}
    table = np.full((len(methods), len(JOINT_NAMES)), np.nan)
    for m, (method, errors) in enumerate(methods.items()):
        where = "" if method is None else f" of method {method!r}"
        unknown = sorted(set(errors) - set(JOINT_NAMES))
        if unknown:
            raise ValueError(f"per_joint_error_bars: unknown joint names {unknown}{where}; "
                             f"known: {list(JOINT_NAMES)}")
        for joint, value in errors.items():
            table[m, JOINT_NAMES.index(joint)] = float(value)
        if (table[m] < 0).any():
            raise ValueError(f"per_joint_error_bars: negative errors{where}: "
                             f"{dict(zip(JOINT_NAMES, table[m].tolist(), strict=True))}")

    fig = Figure(figsize=figsize, dpi=dpi, layout="constrained")
    ax = fig.add_subplot()
    x = np.arange(len(JOINT_NAMES))
    width = 0.8 / len(methods)
    for m, (method, color) in enumerate(zip(methods, _method_colors(len(methods)), strict=True)):
        mean = f"mean {_finite_mean(table[m]):.1f} mm"
        label = mean if method is None else f"{method} ({mean})"
        ax.bar(x + (m - (len(methods) - 1) / 2) * width, np.nan_to_num(table[m]), width,
               color=color, label=label)
    ax.set_xticks(x, [j.replace("_", " ") for j in JOINT_NAMES], rotation=40, ha="right")
    ax.set_xlim(-0.6, len(JOINT_NAMES) - 0.4)
    top = np.nanmax(table) if np.isfinite(table).any() else 1.0
    ax.set_ylim(0, max(top, 1e-3) * (1.12 + 0.07 * len(methods)))  # headroom for the legend
    ax.set_ylabel("mean 3D error (mm)")
    ax.set_title("Averaged joint error" if title is None else title)
    ax.grid(axis="y", alpha=0.3)
    ax.set_axisbelow(True)
    ax.legend(loc="upper left", fontsize="small")
    return _save_figure(fig, path)


def error_over_time(frames: np.ndarray, errors_mm: Mapping[str, np.ndarray], path,
                    threshold_mm: float | None = None, title: str | None = None,
                    figsize: tuple[float, float] = (10, 4), dpi: int = 100) -> Path:
    """Per-frame mean joint error curves, one per method.

    Parameters
    ----------
    frames : ndarray of shape (T,)
        Frame numbers (the x axis).
    errors_mm : dict of str to ndarray of shape (T,)
        Mean joint error of every frame (millimetres) per method; NaN where there is none (the
        curve has a gap there; isolated frames are drawn as dots).
    path : str or Path
        PNG file to write (parent folders are created).
    threshold_mm : float, optional
        Draw a dashed horizontal line here (e.g. 150 mm, "lost") and give the fraction of frames
        above it in the legend.
    title : str, optional
        Default ``"Mean joint error per frame"``.
    figsize : (float, float)
        Inches; the PNG is ``round(figsize * dpi)`` pixels.
    dpi : int

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ValueError
        On no methods, ``frames`` not one-dimensional, or a curve whose shape is not ``(T,)``.
    """
    frames = np.asarray(frames)
    check_shape(frames, ("T",), "frames", where="error_over_time")
    if not errors_mm:
        raise ValueError("error_over_time: no errors given")
    curves = {name: np.asarray(e, dtype=np.float64) for name, e in errors_mm.items()}
    for name, e in curves.items():
        if e.shape != frames.shape:
            raise ValueError(f"error_over_time: errors of {name!r} have shape {e.shape}, "
                             f"but there are {frames.shape[0]} frames")

    fig = Figure(figsize=figsize, dpi=dpi, layout="constrained")
    ax = fig.add_subplot()
    for (name, e), color in zip(curves.items(), _method_colors(len(curves)), strict=True):
        finite = np.isfinite(e)
        label = f"{name} (mean {_finite_mean(e):.1f} mm"
        if threshold_mm is not None and finite.any():
            label += f", {np.mean(e[finite] > threshold_mm):.0%} above {threshold_mm:g} mm"
        ax.plot(frames, e, color=color, lw=1.2, label=label + ")")
        before = np.concatenate([[False], finite[:-1]])
        after = np.concatenate([finite[1:], [False]])
        isolated = finite & ~before & ~after
        ax.plot(frames[isolated], e[isolated], ".", color=color)
    if threshold_mm is not None:
        ax.axhline(threshold_mm, color="0.3", ls="--", lw=1, label=f"{threshold_mm:g} mm")
    values = [e[np.isfinite(e)] for e in curves.values()]
    if threshold_mm is not None:
        values.append(np.array([threshold_mm], dtype=np.float64))
    values = np.concatenate(values)
    top = values.max() if values.size else 1.0
    ax.set_ylim(0, max(top, 1e-3) * (1.12 + 0.07 * (len(curves) + 1)))  # headroom for the legend
    ax.set_xlabel("frame")
    ax.set_ylabel("mean joint error (mm)")
    ax.set_title("Mean joint error per frame" if title is None else title)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize="small")
    return _save_figure(fig, path)


def skeleton_3d_image(skeletons: list[tuple[np.ndarray, np.ndarray, list]], size: tuple[int, int],
                      cameras: np.ndarray | None = None, title: str | None = None
                      ) -> np.ndarray:
    """A Matplotlib 3D view of one frame's skeletons, as a BGR image.

    Parameters
    ----------
    skeletons : list of (joints, bones, colors)
        Each: joints, ndarray of shape (15, 3) (metres, Z-up world; a skeleton with a non-finite
        joint is left out), bones, ndarray of shape (B, 2) of joint indices, and colors, B RGB
        triples in [0, 1] (one per bone).
    size : (int, int)
        Width and height of the image, pixels.
    cameras : ndarray of shape (C, 3), optional
        Camera centres, drawn as points; the view is not widened to them.
    title : str, optional

    Returns
    -------
    ndarray of shape (H, W, 3), uint8, BGR
    """
    w, h = (int(v) for v in size)
    if min(w, h) < 16:
        raise ValueError(f"skeleton_3d_image: size must be at least 16x16, got {size}")
    dpi = 100
    fig = Figure(figsize=(w / dpi, h / dpi), dpi=dpi, facecolor="#14161b")
    ax = fig.add_subplot(projection="3d", facecolor="#14161b")
    shown = [s for s in skeletons if np.isfinite(np.asarray(s[0], dtype=np.float64)).all()]
    points = (np.concatenate([np.asarray(s[0], dtype=np.float64) for s in shown])
              if shown else np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.8]]))
    for joints, bones, colors in shown:
        joints = np.asarray(joints, dtype=np.float64)
        for (a, b), color in zip(np.asarray(bones), colors, strict=True):
            ax.plot(*joints[[a, b]].T, color=color, linewidth=2)
        ax.scatter(*joints.T, color=colors[0], s=6, depthshade=False)
    centre = (points.min(axis=0) + points.max(axis=0)) / 2
    half = max(float(np.ptp(points, axis=0).max()) / 2, 0.9) * 1.1
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(min(0.0, points[:, 2].min()), min(0.0, points[:, 2].min()) + 2 * half)
    if cameras is not None and len(cameras):
        inside = (np.abs(np.asarray(cameras)[:, :2] - centre[:2]) <= half).all(axis=1)
        ax.scatter(*np.asarray(cameras)[inside].T, color="#6fa8ff", marker="^", s=30)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=20, azim=-60)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_pane_color((0.12, 0.13, 0.16, 1.0))
        axis.label.set_color("#9aa3b2")
        axis.set_tick_params(colors="#9aa3b2", labelsize=7)
    ax.set_xlabel("x (m)", fontsize=8)
    ax.set_ylabel("y (m)", fontsize=8)
    ax.set_zlabel("z (m)", fontsize=8)
    if title:
        ax.set_title(title, color="#dde1e8", fontsize=9)
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.95 if title else 1)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba())
    return np.ascontiguousarray(rgba[:h, :w, 2::-1])
