"""eetrack: markerless 3D human motion capture by tracking end-effectors in multi-view video.

The public API, importable from the top level (loaded on first use, so that ``import eetrack``
stays fast):

- reading data: :class:`SequenceFolder` (a sequence folder), :func:`load_config`;
- tracking: :class:`TrackConfig`, :func:`track`, :data:`METHODS`; a whole run as ``eetrack track``
  does it (detection, start, checkpoints, outputs): :func:`run_sequence`; the time offsets of
  cameras out of step, as ``eetrack sync``: :func:`sync_sequence`; the extrinsics from the
  person's keypoints, as ``eetrack calibrate keypoints``: :func:`calibrate_sequence`;
- models: :func:`load_prior`, :func:`load_appearance`, :func:`train_prior`,
  :func:`train_appearance`;
- results: :func:`write_outputs`, :func:`load_joints`, :func:`evaluate_result`,
  :func:`write_viewer` (the 3D viewer page);
- calibration: :func:`calibrate_board` (cameras from a board), :func:`bundle_adjust`;
- test data: :func:`synthesize`.

The package layout and the conventions are described in ``docs/data-flow.md`` and
``docs/conventions.md``.
"""

from importlib import import_module

__version__ = "0.1.0"

#: public name -> module that defines it
_PUBLIC = {
    "METHODS": "eetrack.inference.methods",
    "SequenceFolder": "eetrack.io.sequence",
    "TrackConfig": "eetrack.inference.tracker",
    "bundle_adjust": "eetrack.calibration.bundle",
    "calibrate_board": "eetrack.calibration.board",
    "calibrate_sequence": "eetrack.pipeline.keypoint_calibration",
    "evaluate_result": "eetrack.reporting.outputs",
    "load_appearance": "eetrack.observation.limbs.appearance",
    "load_config": "eetrack.config.configfile",
    "load_joints": "eetrack.reporting.outputs",
    "load_prior": "eetrack.motion.prior",
    "run_sequence": "eetrack.pipeline.run",
    "sync_sequence": "eetrack.pipeline.sync",
    "synthesize": "eetrack.synthetic.sequences",
    "track": "eetrack.inference.tracker",
    "train_appearance": "eetrack.training.appearance",
    "train_prior": "eetrack.training.prior",
    "write_outputs": "eetrack.reporting.outputs",
    "write_viewer": "eetrack.export.viewer",
}

__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    if name in _PUBLIC:
        return getattr(import_module(_PUBLIC[name]), name)
    raise AttributeError(f"module 'eetrack' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_PUBLIC])
