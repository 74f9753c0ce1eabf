"""The 3D viewer of a tracking result: one self-contained HTML page (``eetrack view``).

The page (:func:`write_viewer`) holds everything it shows and needs no network: three.js
(``viewer_assets/three.bundle.min.js``, vendored from npm by ``tools/vendor_three.sh``, its
licence in ``viewer_assets/LICENSE.three.txt``), the page's script (``viewer_assets/viewer.js``)
and the data (:func:`viewer_data`, JSON in a ``<script type="application/json">``), all inlined.
It shows

- every person's tracked skeleton (15 joints, :data:`eetrack.reporting.overlays.SKELETON_BONES`)
  and cone model (the truncated cones' axis ends of :func:`eetrack.geometry.projection.part_ends`
  and their radii) over time, with play/pause, a time slider, the frame number, orbit and zoom
  (three.js's ``OrbitControls``), a floor grid and the cameras as frusta with their names;
- the ground truth, where the sequence has one, and the per-frame error as a small plot linked to
  the slider, the frames where the tracker lost the subject (``report.json``'s ``lost_frames``)
  and those not tracked marked in red;
- optionally every camera's image of the current frame with the projected model
  (:func:`eetrack.reporting.overlays.draw_cones`), downscaled JPEG inlined as ``data:`` URLs and
  sized so that the page stays under :data:`MAX_PAGE_BYTES`.

The data's ``people`` is a list, one entry per tracked person, each in its own colour
(:data:`PERSON_COLORS`); outputs hold one person today. Lengths are metres in the Z-up world of
docs/conventions.md, rounded to 0.1 mm; a missing value (a frame not tracked) is ``null``.
"""

from __future__ import annotations

import base64
import json
import os
import re
import warnings
from importlib import resources
from pathlib import Path

import cv2
import numpy as np

from eetrack.export.exports import ExportError, TrackedOutput, check_replaceable, load_output
from eetrack.geometry.body import JOINT_NAMES, PART_JOINTS, PART_NAMES, BodyShape
from eetrack.geometry.projection import NEAR_M, default_template, part_ends, project_parts
from eetrack.io.owned_folder import note_written
from eetrack.io.safe_write import WriteError, write_bytes, write_text
from eetrack.io.sequence import SequenceError, SequenceFolder
from eetrack.reporting.overlays import (
    GROUNDTRUTH_COLOR,
    OVERLAY_TEMPLATE_DENSITY,
    PART_COLORS,
    SKELETON_BONES,
    draw_cones,
    draw_skeleton,
)

__all__ = ["MAX_PAGE_BYTES", "PERSON_COLORS", "page_data", "render_page", "screenshot",
           "viewer_data", "write_viewer"]

#: the page's size limit with camera images (bytes); the images are shrunk to stay below it
MAX_PAGE_BYTES = 20_000_000
#: RGB hex colour of the skeleton of person 0, 1, ...
PERSON_COLORS = ("#ffffff", "#ffd400", "#00e5ff", "#ff4fd8", "#9dff00", "#ff8a00")
#: widest camera image in the page, pixels; JPEG quality of the images
IMAGE_WIDTH, JPEG_QUALITY = 360, 70
#: the frusta's depth as a fraction of the distance from the camera to the subject
FRUSTUM_FRACTION = 0.12
_ASSETS = "viewer_assets"
_DATA_ID = "eetrack-data"


def _hex(bgr: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*bgr[::-1])


def _flat(values: np.ndarray, decimals: int = 4) -> list:
    """Values as a flat list of rounded floats, ``None`` where not finite."""
    flat = np.round(np.asarray(values, dtype=np.float64).ravel(), decimals)
    return [float(v) if np.isfinite(v) else None for v in flat]


def _person(tracked: TrackedOutput, shape: BodyShape, index: int) -> dict:
    """One person's entry of the page data: joints (T, 15, 3), cone ends (T, S, 2, 3), radii."""
    radius_m = shape.radii_array()
    ends = np.full((len(tracked.frames), len(PART_NAMES), 2, 3), np.nan)
    finite = np.isfinite(tracked.joints).all(axis=(1, 2))
    if finite.any():
        ends[finite] = part_ends(tracked.joints[finite], radius_m)
    method = tracked.report.get("method")
    return {"name": f"tracked ({method})" if method else "tracked",
            "color": PERSON_COLORS[index % len(PERSON_COLORS)],
            "joints": _flat(tracked.joints), "cone_ends": _flat(ends),
            "cone_radii": _flat(radius_m)}


def _frame_errors(tracked: TrackedOutput, gt: np.ndarray | None) -> np.ndarray:
    """The mean joint error (mm) of every frame: ``report.json``'s, else computed; NaN if none."""
    errors = np.full(len(tracked.frames), np.nan)
    per_frame = tracked.report.get("per_frame_error_mm")
    evaluated = tracked.report.get("evaluated_frames")
    if isinstance(per_frame, list) and isinstance(evaluated, list) and \
            len(per_frame) == len(evaluated):
        for frame, value in zip(evaluated, per_frame, strict=True):
            row = int(frame) - int(tracked.frames[0])
            if 0 <= row < len(errors) and value is not None:
                errors[row] = float(value)
    elif gt is not None:
        with np.errstate(invalid="ignore"):
            errors = 1000 * np.linalg.norm(tracked.joints - gt, axis=-1).mean(axis=-1)
    return errors


def _cameras(sequence: SequenceFolder, centre: np.ndarray) -> list[dict]:
    """Every camera's name, optical centre and the 4 corners of its frustum (world, metres)."""
    out = []
    for cam in sequence.cameras:
        position = -cam.R.T @ cam.t
        depth = FRUSTUM_FRACTION * max(float(np.linalg.norm(centre - position)), 1.0)
        w, h = cam.size
        pixels = np.array([[0, 0, 1], [w, 0, 1], [w, h, 1], [0, h, 1]], dtype=np.float64)
        rays = np.linalg.solve(cam.K, pixels.T).T  # camera coordinates at z = 1
        corners = (cam.R.T @ (depth * rays - cam.t).T).T
        out.append({"name": cam.name, "size": [int(w), int(h)], "centre": _flat(position),
                    "corners": _flat(corners)})
    return out


def _encode_views(sequence: SequenceFolder, frame: int, joints: np.ndarray,
                  gt: np.ndarray | None, radius_m: np.ndarray, width: int, template) -> list:
    """Every camera's image of one frame with the cones (and the ground truth), as JPEG bytes."""
    tracked = bool(np.isfinite(joints).all())
    proj = project_parts(joints[None], radius_m, sequence.cameras) if tracked else None
    encoded = []
    for c, cam in enumerate(sequence.cameras):
        image = sequence.image(frame, c)
        scale = min(1.0, width / image.shape[1])
        thickness = max(1, round(1.5 / scale))
        if gt is not None and np.isfinite(gt).all():
            px, depth = cam.project(gt, return_depth=True)
            image = draw_skeleton(image, np.where((depth > NEAR_M)[:, None], px, np.nan),
                                  radius=2 * thickness, thickness=thickness)
        if tracked:
            image = draw_cones(image, proj, 0, c, template, thickness=thickness, legend=False)
        if scale < 1:
            size = (max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale)))
            image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        if not ok:
            raise ExportError(f"{sequence.path}: OpenCV could not encode frame {frame} as JPEG")
        encoded.append(data.tobytes())
    return encoded


def _images(tracked: TrackedOutput, sequence: SequenceFolder, gt: np.ndarray | None,
            shape: BodyShape, budget_bytes: int, width: int = IMAGE_WIDTH) -> dict:
    """Every camera's image of every frame, as ``data:`` URLs, at most ``budget_bytes`` in all.

    The first frame is encoded at ``width`` pixels; where all frames would exceed the budget at
    that size, the width shrinks in proportion (JPEG bytes grow about with the pixel count).
    """
    T, C = len(tracked.frames), len(sequence.cameras)
    radius_m, template = shape.radii_array(), default_template(OVERLAY_TEMPLATE_DENSITY)

    def encode(row: int, w: int) -> list:
        return _encode_views(sequence, int(tracked.frames[row]), tracked.joints[row],
                             None if gt is None else gt[row], radius_m, w, template)

    first = encode(0, width)
    per_frame = 4 / 3 * sum(map(len, first)) + 30 * C  # base64 and the JSON around it
    if per_frame * T > budget_bytes:
        width = max(32, int(width * np.sqrt(budget_bytes / (per_frame * T)) * 0.95))
        first = encode(0, width)
    urls = [[] for _ in range(C)]
    for row in range(T):
        for c, jpeg in enumerate(first if row == 0 else encode(row, width)):
            urls[c].append("data:image/jpeg;base64," + base64.b64encode(jpeg).decode("ascii"))
    return {"width": int(width), "cameras": urls}


def viewer_data(tracked: TrackedOutput, sequence: SequenceFolder | None = None,
                images: bool = False, image_budget_bytes: int = MAX_PAGE_BYTES - 2_000_000
                ) -> dict:
    """The page's data (module docstring) of one tracking output.

    Parameters
    ----------
    tracked : TrackedOutput
        :func:`eetrack.export.exports.load_output` of the output folder: T frames.
    sequence : SequenceFolder, optional
        Its cameras (frusta), ground truth and, with ``images``, images; without it the page
        shows the skeleton, the cones and ``report.json``'s per-frame errors only.
    images : bool
        Inline every camera's image of every frame with the projected model.
    image_budget_bytes : int
        The images' share of the page, bytes.

    Returns
    -------
    dict
        JSON-ready: ``frames`` (T sequence frame numbers), ``fps``, ``joint_names``, ``bones``
        ((J - 1, 2) joint indices), ``parts`` (name, joint pair and colour of the S = 10 cones),
        ``people`` (list of dicts: ``name``, ``color``, ``joints`` (T * 15 * 3 floats),
        ``cone_ends`` (T * S * 2 * 3), ``cone_radii`` (S * 2)), ``groundtruth`` (``color`` and
        ``joints``, or None), ``error_mm`` (T), ``lost`` (T booleans), ``cameras`` (``name``,
        ``size``, ``centre`` (3), ``corners`` (4 * 3)) and ``images`` (``width`` and per camera
        T JPEG ``data:`` URLs, or None).
    """
    T = len(tracked.frames)
    shape = tracked.body()
    gt = None
    if sequence is not None and sequence.groundtruth is not None:
        truth = sequence.groundtruth
        inside = tracked.frames < truth.n_frames
        gt = np.full((T, len(JOINT_NAMES), 3), np.nan)
        rows = tracked.frames[inside]
        gt[inside] = np.where(truth.valid[rows, None, None], truth.joints[rows], np.nan)
    lost = ~np.isfinite(tracked.joints).all(axis=(1, 2))
    lost |= np.isin(tracked.frames, [int(f) for f in tracked.report.get("lost_frames") or []])
    finite = tracked.joints[np.isfinite(tracked.joints).all(axis=-1)]
    centre = finite.mean(axis=0) if len(finite) else np.zeros(3)
    return {
        "version": 1,
        "title": tracked.path.name,
        "frames": [int(f) for f in tracked.frames],
        "fps": float(tracked.fps),
        "joint_names": list(JOINT_NAMES),
        "bones": SKELETON_BONES.tolist(),
        "parts": [{"name": name, "joints": PART_JOINTS[s].tolist(),
                   "color": _hex(PART_COLORS[name])} for s, name in enumerate(PART_NAMES)],
        "people": [_person(tracked, shape, 0)],
        "groundtruth": None if gt is None else {"color": _hex(GROUNDTRUTH_COLOR),
                                                "joints": _flat(gt)},
        "error_mm": _flat(_frame_errors(tracked, gt), 1),
        "lost": lost.tolist(),
        "cameras": [] if sequence is None else _cameras(sequence, centre),
        "images": (None if sequence is None or not images else
                   _images(tracked, sequence, gt, shape, image_budget_bytes)),
    }


def _asset(name: str) -> str:
    return resources.files("eetrack.export").joinpath(_ASSETS, name).read_text("utf-8")


def _script_safe(code: str) -> str:
    """JavaScript that cannot end the ``<script>`` element it is inlined in."""
    return re.sub(r"</(script)", r"<\\/\1", code, flags=re.IGNORECASE).replace("<!--", "<\\!--")


def page_data(html: str) -> dict:
    """The data of a page written by :func:`write_viewer` (or :func:`render_page`).

    Parameters
    ----------
    html : str
        The page.

    Returns
    -------
    dict
        :func:`viewer_data`'s dict, as the page's script reads it.
    """
    start_tag = f'<script type="application/json" id="{_DATA_ID}">'
    start = html.index(start_tag) + len(start_tag)
    return json.loads(html[start:html.index("</script>", start)])


def render_page(data: dict) -> str:
    r"""The HTML page of a data dict, with three.js and the viewer's script inlined.

    Parameters
    ----------
    data : dict
        :func:`viewer_data`'s dict (or one like it, e.g. with more ``people``).

    Returns
    -------
    str
        The page: the template ``viewer_assets/viewer.html`` with the data as JSON (every ``<``
        written ``\u003c``, so no text in it can end its element), three.js and its licence
        and ``viewer_assets/viewer.js``.
    """
    licence = _asset("LICENSE.three.txt").replace("*/", "* /")
    text = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("<", "\\u003c")
    parts = {"TITLE": f"eetrack: {data.get('title', '')}".replace("&", "&amp;")
             .replace("<", "&lt;"),
             "DATA_ID": _DATA_ID, "DATA": text,
             "LICENSE": licence, "THREE": _script_safe(_asset("three.bundle.min.js")),
             "VIEWER": _script_safe(_asset("viewer.js"))}
    # one pass over the template's markers: no inserted text is searched for markers again
    return re.sub(r"@@([A-Z_]+)@@", lambda m: parts[m.group(1)], _asset("viewer.html"))


def write_viewer(output, path=None, sequence=None, images: bool | None = None,
                 overwrite: bool = True) -> Path:
    """Write the 3D viewer page of a tracking output folder (module docstring).

    Parameters
    ----------
    output : str or Path
        The output folder of ``eetrack track``.
    path : str or Path, optional
        The HTML file to write; default ``view.html`` in the output folder.
    sequence : str or Path, optional
        The sequence folder; default ``report.json``'s ``"sequence"`` (where it exists).
    images : bool, optional
        Inline the camera images; default: when ``sequence`` is given.
    overwrite : bool
        Replace an existing file outside the output folder (the command line's ``--overwrite``;
        :func:`eetrack.export.exports.check_replaceable`). The page must end in ``.html``, so that
        nothing else of the output folder can be written over, and never lies in the sequence.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ExportError
        If the output folder cannot be read, ``sequence`` is not a sequence folder, or the page
        cannot be written.
    """
    tracked = load_output(output, sequence)
    images = sequence is not None if images is None else images
    target = tracked.path / "view.html" if path is None else Path(path)
    if target.suffix.lower() != ".html":
        raise ExportError(f"{target}: the viewer page needs the suffix .html")
    if not target.parent.is_dir():
        raise ExportError(f"{target}: no such folder {target.parent}")
    check_replaceable(target, tracked, overwrite)
    seq = None
    if tracked.sequence is not None and sequence is None and not tracked.sequence.is_dir():
        warnings.warn(f"{tracked.path / 'report.json'}: its sequence {tracked.sequence} is not "
                      f"reachable from here: the page has no cameras, images or ground truth and "
                      f"plays at {tracked.fps:g} fps; pass --sequence",
                      stacklevel=2)
    if tracked.sequence is not None and (sequence is not None or tracked.sequence.is_dir()):
        try:
            seq = SequenceFolder.open(tracked.sequence)
        except SequenceError as err:
            raise ExportError(str(err)) from None
    try:
        recorded = tracked.report.get("cameras")
        if seq is not None and isinstance(recorded, list) and recorded != seq.camera_names:
            raise ExportError(f"{tracked.path} was tracked with cameras {recorded}, but "
                              f"{seq.path} has {seq.camera_names}: another sequence")
        if seq is not None and tracked.frames[-1] >= seq.n_frames:
            raise ExportError(f"{tracked.path / 'joints.npz'}: frames up to "
                              f"{tracked.frames[-1]} but {seq.path} has {seq.n_frames}")
        data = viewer_data(tracked, seq, images=images)
    finally:
        if seq is not None:
            seq.close()
    try:
        written = write_text(target, render_page(data))
    except WriteError as err:
        raise ExportError(str(err)) from None
    note_written(written)  # eetrack's own, where it lies in the output folder
    return written


def screenshot(page, png, frame: int = 0, size: tuple[int, int] = (1280, 720),
               overwrite: bool = True) -> Path:
    """A PNG screenshot of a viewer page in headless Chromium (:mod:`eetrack.export.browser`).

    Parameters
    ----------
    page : str or Path
        A page of :func:`write_viewer`.
    png : str or Path
        The PNG to write.
    frame : int
        The row of the page's frames to show (clipped to the last).
    size : (int, int)
        Width and height of the browser's viewport, pixels.
    overwrite : bool
        Replace an existing ``png``.

    Returns
    -------
    Path
        ``png``.

    Raises
    ------
    ExportError
        If ``png`` does not end in ``.png``, exists and ``overwrite`` is not set, no Chromium is
        found or the page does not load.
    """
    from eetrack.export.browser import BrowserError, Chromium

    png = Path(png)
    if png.suffix.lower() != ".png":
        raise ExportError(f"{png}: the screenshot needs the suffix .png")
    if os.path.lexists(png) and not overwrite:
        raise ExportError(f"{png}: exists; pass --overwrite to replace it, or choose another "
                          "--screenshot")
    try:
        with Chromium(*size) as browser:
            browser.open(page)
            browser.evaluate(f"window.eetrackViewer.setFrame({int(frame)})")
            image = browser.screenshot()
    except BrowserError as err:
        raise ExportError(f"{png}: {err}") from None
    ok, encoded = cv2.imencode(".png", np.ascontiguousarray(image[:, :, ::-1]),
                               [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise ExportError(f"{png}: OpenCV could not encode the screenshot")
    try:
        written = write_bytes(png, encoded.tobytes())
    except WriteError as err:
        raise ExportError(str(err)) from None
    note_written(written)
    return written
