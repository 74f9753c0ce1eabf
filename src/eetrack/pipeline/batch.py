"""Many tracking runs on a Dask cluster (``eetrack batch``).

A batch is a list of :class:`Trial` (every sequence under every configuration, see
:func:`plan_trials`). :func:`run_batch` sends each one, as a task, to the workers of a Dask
cluster: a local one by default (one process per worker, one thread each), or an existing one
by its scheduler address. Each task is one tracking run exactly as ``eetrack track`` does it
(:func:`run_trial` calls :func:`eetrack.pipeline.run.run_sequence`: keypoint detection where the
run needs it, the automatic start, checkpoints, the outputs), so its output folder
``OUT/<sequence name>[__<config name>]/`` holds what ``eetrack track`` writes, and with the same
seed the same ``joints.npz``. A trial always resumes from its checkpoint
(``OUT/.<trial name>.checkpoint``) when an interrupted batch left one.

With time offsets (``eetrack batch --offsets NAME``) every trial reads its sequence's own offsets
file ``SEQ/NAME`` (written by ``eetrack sync SEQ --out SEQ/NAME``) as ``eetrack track --offsets``
does; a sequence without that file, or with one that is not an offsets file, stops the batch
before any trial starts, in one line that names it.

A failed trial is recorded with its one-line error and does not stop the others. A trial whose
folder already holds a complete run (``report.json`` ``"status": "complete"``) of the same
sequence, configuration and frames is skipped, so an interrupted batch can be started again; a
complete run of anything else there is not taken for the trial's result: the trial fails with a
line that says so (remove the folder, or give another ``OUT``). ``OUT/batch.json`` and
``OUT/batch.md`` summarise every trial (sequence, configuration, status, mean error, seconds per
frame, error) and are rewritten after each finished trial; the complete trials of an earlier
batch into the same ``OUT`` that are not trials of this one keep their rows, with the status
``earlier``.

The workers must see the sequence folders and ``OUT`` at the same paths as the caller (paths are
made absolute; a configuration's ``prior`` and ``appearance`` are read as written) and should run
one thread each (``dask worker ADDRESS --nthreads 1``): a tracking run keeps a core busy. The
local cluster starts its workers as new Python processes, so a script that calls
:func:`run_batch` needs the ``if __name__ == "__main__":`` guard of :mod:`multiprocessing`.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from distributed import Client, LocalCluster, as_completed
from tqdm import tqdm

from eetrack.calibration.offsets import read_offsets
from eetrack.config.configfile import to_dict
from eetrack.inference.tracker import TrackConfig
from eetrack.io.owned_folder import protected_reason
from eetrack.io.safe_write import read_json, write_text
from eetrack.pipeline.run import run_sequence
from eetrack.reporting.outputs import complete_report

__all__ = ["BatchError", "Trial", "plan_trials", "row_text", "run_batch", "run_trial"]

#: environment of the local cluster's workers: one core each (dask already sets OMP, MKL and
#: OpenBLAS to one thread); numba's parallel loops and OpenCV would otherwise use every core
WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OPENCV_FOR_THREADS_NUM": "1"}

class BatchError(ValueError):
    """A batch that cannot run as asked (the message names the trial or folder)."""


@dataclass(frozen=True)
class Trial:
    """One tracking run of a batch.

    Attributes
    ----------
    sequence : Path
        The sequence folder.
    config : TrackConfig
    config_name : str or None
        Name of the configuration (a TOML file's stem), or None for a batch of one
        configuration.
    offsets : Path or None
        The sequence's time offsets file (``eetrack track --offsets``), or None.
    """

    sequence: Path
    config: TrackConfig
    config_name: str | None = None
    offsets: Path | None = None

    @property
    def name(self) -> str:
        """Name of the trial's output folder: ``<sequence name>[__<config name>]``."""
        stem = Path(os.path.abspath(self.sequence)).name
        return stem if self.config_name is None else f"{stem}__{self.config_name}"


def plan_trials(sequences: Iterable, configs: Iterable[tuple[str | None, TrackConfig]],
                offsets: str | None = None) -> list[Trial]:
    """Every sequence under every configuration.

    Parameters
    ----------
    sequences : iterable of str or Path
        Sequence folders (they are opened by the tasks, not here).
    configs : iterable of (str or None, TrackConfig)
        Named configurations; a single one may be unnamed (None).
    offsets : str, optional
        The name of every sequence's time offsets file inside its folder (``offsets.toml``);
        each is read here, so that a missing or broken one stops the batch before it starts.

    Returns
    -------
    list of Trial
        Sequence-major order.

    Raises
    ------
    BatchError
        If two trials would write the same output folder, or a sequence's offsets file is
        missing or not an offsets file.
    """
    configs = list(configs)
    files = {Path(s): _offsets_file(Path(s), offsets) for s in sequences}
    trials = [Trial(s, config, name, files[s]) for s in files for name, config in configs]
    seen: dict[str, Trial] = {}
    def named(trial: Trial) -> str:
        return str(trial.sequence) + ("" if trial.config_name is None
                                      else f" ({trial.config_name})")

    for trial in trials:
        other = seen.setdefault(trial.name, trial)
        if other is not trial:
            raise BatchError(f"{named(other)} and {named(trial)} would both write {trial.name}: "
                             "sequence folders and configuration files need different names")
    return trials


def _offsets_file(sequence: Path, name: str | None) -> Path | None:
    """``sequence / name``, checked to be a readable offsets file (None without a name)."""
    if name is None:
        return None
    if Path(name).name != name:
        raise BatchError(f"--offsets {name}: give the name of the file inside every sequence "
                         "folder (such as offsets.toml), not a path")
    path = sequence / name
    if not path.is_file():
        raise BatchError(f"{path}: no offsets file in the sequence folder {sequence} (write it "
                         f"with `eetrack sync {sequence} --out {path}`)")
    try:
        read_offsets(path)
    except ValueError as err:
        raise BatchError(str(err)) from None
    return path


def run_trial(trial: Trial, folder: Path, frames: Callable[[int], range] | None = None,
              figures: bool = True) -> dict:
    """Run one trial as ``eetrack track`` does and return its summary (the task of a batch).

    Parameters
    ----------
    trial : Trial
    folder : Path
        Its output folder; it must not exist or be empty.
    frames : callable, optional
        Given the sequence's frame count, the frames to track (``eetrack batch`` passes its
        ``--frames`` parser); default all.
    figures : bool
        Also draw the figures of the output folder.

    Returns
    -------
    dict
        The trial's row of the summary: ``sequence``, ``config`` (its name), ``folder`` (the
        output folder's name), ``status`` (``complete``, or ``failed``), ``mean_error_mm``
        (None without ground truth), ``seconds_per_frame`` and ``seconds_per_frame_median``
        (the mean includes numba's compilation in a worker's first trial) and ``error`` (the
        one-line error of a failed trial, else None).
    """
    def show(message, category, filename, lineno, file=None, line=None):
        print(f"eetrack batch: {trial.name}: warning: {' '.join(str(message).split())}",
              file=sys.stderr)

    try:
        with warnings.catch_warnings():  # one line per warning, naming the trial, in any worker
            warnings.showwarning = show
            folder = Path(folder)
            reason = protected_reason(folder, [trial.sequence])
            if reason is not None:  # OUT/<name> is the sequence itself: never touched
                raise BatchError(f"{folder}: {reason}; give another --out")
            if folder.is_dir() and any(folder.iterdir()):
                raise BatchError(f"{folder}: holds no complete run (report.json); remove it to "
                                 "run the trial again")
            report = run_sequence(trial.sequence, trial.config, folder, frames=frames,
                                  figures=figures, resume=True, progress=False,
                                  offsets=trial.offsets)
    except Exception as err:  # a failed trial is reported, the batch goes on
        return _record(trial, "failed", error=_error_line(err))
    return _record(trial, "complete", report)


def _check_sequences(trials: list[Trial], out: Path, local: bool) -> None:
    """Refuse an ``out`` that is a trial's sequence folder, and (``local``) a missing folder.

    A remote cluster's workers may see other files than this machine: not checked then.
    """
    inside = [t.sequence for t in trials if Path(os.path.realpath(t.sequence)) == Path(
        os.path.realpath(out))]
    if inside:
        raise BatchError(f"--out {out}: is the sequence folder {inside[0]}; give another --out")
    missing = sorted({str(t.sequence) for t in trials
                      if not (Path(t.sequence) / "calibration.toml").is_file()})
    if missing and local:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise BatchError(f"{missing[0]}{more}: not a sequence folder (no calibration.toml); "
                         "nothing was run")


def run_batch(trials: list[Trial], out: Path, *, frames: Callable[[int], range] | None = None,
              figures: bool = True, scheduler: str | None = None, workers: int | None = None,
              progress: bool = False) -> list[dict]:
    """Run every trial not yet complete on a Dask cluster and summarise the batch.

    Parameters
    ----------
    trials : list of Trial
        From :func:`plan_trials`.
    out : Path
        Folder of the trials' output folders and of ``batch.json`` and ``batch.md``.
    frames : callable, optional
        Given a sequence's frame count, the frames to track; default all.
    figures : bool
        Also draw every output folder's figures.
    scheduler : str, optional
        Address of an existing cluster's scheduler (``tcp://host:8786``); default: a local
        cluster of ``workers`` processes, one thread each.
    workers : int, optional
        Workers of the local cluster (default: one per core, at most one per trial to run).
    progress : bool
        Show a progress bar over the trials.

    Returns
    -------
    list of dict
        One row per trial, in the order of ``trials``, as :func:`run_trial` returns them
        (sequence paths made absolute), with status ``complete``, ``failed`` or ``skipped``
        (complete before this call).

    Raises
    ------
    BatchError
        If ``out`` is a file, both ``scheduler`` and ``workers`` are given, a sequence folder
        has no calibration (on a local cluster), or the scheduler cannot be reached (nothing
        is written then).
    """
    out = Path(os.path.abspath(out))
    if out.exists() and not out.is_dir():
        raise BatchError(f"{out} is a file, not a folder")
    if scheduler is not None and workers is not None:
        raise BatchError("give a scheduler address or a number of local workers, not both")
    trials = [_absolute(trial) for trial in trials]
    _check_sequences(trials, out, local=scheduler is None)
    _check_summaries(out)
    records: list[dict | None] = []
    for trial in trials:
        report = complete_report(out / trial.name)
        other = None if report is None else _other_run(report, trial, frames)
        records.append(None if report is None else _record(trial, "skipped", report)
                       if other is None else _record(trial, "failed", error=(
                           f"{out / trial.name}: holds a complete run of another {other}; "
                           "remove it to run the trial, or give another --out")))
    pending = [i for i, record in enumerate(records) if record is None]
    earlier = _earlier_rows(out, trials)
    if not pending:
        out.mkdir(parents=True, exist_ok=True)
        _write_summary(out, trials, records, earlier)
        return records
    local = workers or min(len(pending), os.cpu_count() or 1)
    with _client(scheduler, local) as client, tqdm(total=len(pending), disable=not progress,
                                                    desc="trials", unit="trial") as bar:
        out.mkdir(parents=True, exist_ok=True)  # once the cluster is there
        _write_summary(out, trials, records, earlier)
        futures = {client.submit(run_trial, trials[i], out / trials[i].name,
                                 frames, figures, pure=False): i for i in pending}
        for future in as_completed(futures):
            i = futures[future]
            try:
                records[i] = future.result()
            except Exception as err:  # the task itself was lost (a worker died)
                records[i] = _record(trials[i], "failed", error=_error_line(err))
            _write_summary(out, trials, records, earlier)
            bar.update()
    return records


def row_text(row: dict) -> str:
    """One line of a trial's summary row: folder, status, speed, error (mm) or what failed."""
    parts = [row["status"]]
    if row["seconds_per_frame_median"] is not None:
        parts.append(f"{row['seconds_per_frame_median']:.3f} s/frame (median)")
    if row["mean_error_mm"] is not None:
        parts.append(f"mean joint error {row['mean_error_mm']:.1f} mm")
    if row["error"]:
        parts.append(row["error"])
    return f"{row['folder']}: {', '.join(parts)}"


@contextlib.contextmanager
def _client(scheduler: str | None, workers: int):
    """A client of the cluster at ``scheduler``, or of a new local one of ``workers`` processes."""
    if scheduler is not None:
        try:
            client = Client(scheduler)
        except (OSError, TimeoutError, ValueError, TypeError) as err:  # unreachable, malformed
            raise BatchError(f"--scheduler {scheduler}: {_error_line(err)} (expected an address "
                             "like tcp://host:8786)") from None
        with client:
            yield client
        return
    with (LocalCluster(n_workers=workers, threads_per_worker=1, host="127.0.0.1",
                       dashboard_address=None, env=WORKER_ENV) as cluster,
          Client(cluster) as client):
        yield client


def _absolute(trial: Trial) -> Trial:
    """The trial with an absolute sequence path (workers may run elsewhere)."""
    return Trial(Path(os.path.abspath(trial.sequence)), trial.config, trial.config_name,
                 None if trial.offsets is None else Path(os.path.abspath(trial.offsets)))


def _other_run(report: dict, trial: Trial, frames: Callable[[int], range] | None
               ) -> str | None:
    """What differs between a complete run's report and the trial, or None if it is the trial.

    Returns ``"sequence"``, ``"configuration"``, ``"time offsets"`` or ``"frame range"``. The
    offsets are the trial's offsets file as it is now. The frames asked for are
    found from the sequence's frame count in the report (``"sequence_frames"``; a report
    without it, or a ``--frames`` that does not parse for it, counts as another run).
    """
    if Path(os.path.abspath(report.get("sequence", ""))) != trial.sequence:
        return "sequence"
    if report.get("configuration") != json.loads(json.dumps(to_dict(trial.config))):
        return "configuration"
    recorded = _as_dict(report.get("time_offsets")).get("offsets") or {}
    try:
        wanted = {} if trial.offsets is None else read_offsets(trial.offsets)
    except ValueError:
        wanted = None
    if recorded != wanted:
        return "time offsets"
    n = report.get("sequence_frames")
    try:
        asked = None if n is None else list(range(n) if frames is None else frames(n))
    except ValueError:
        asked = None
    return None if asked is not None and asked == report.get("frames") else "frame range"


def _earlier_rows(out: Path, trials: list[Trial]) -> list[dict]:
    """Complete trials of an earlier ``batch.json`` in ``out`` that are not trials of this one.

    Only rows whose status was ``complete``, ``skipped`` or ``earlier`` and whose folder still
    holds a complete run, with the status ``earlier``; an earlier failure or a removed folder
    is not carried over.
    """
    try:
        rows = json.loads((out / "batch.json").read_text())["trials"]
    except (OSError, ValueError, KeyError, TypeError, RecursionError):
        return []
    names = {trial.name for trial in trials}
    return [{**r, "status": "earlier"} for r in rows
            if isinstance(r, dict) and isinstance(r.get("folder"), str)
            and r["folder"] not in names and r.get("status") in ("complete", "skipped", "earlier")
            and complete_report(out / r["folder"]) is not None]


def _record(trial: Trial, status: str, report: dict | None = None, error: str | None = None
            ) -> dict:
    """A trial's row of the summary."""
    report = report or {}
    return {"sequence": str(trial.sequence), "config": trial.config_name, "folder": trial.name,
            "status": status, "mean_error_mm": report.get("mean_error_mm"),
            "seconds_per_frame": report.get("seconds_per_frame"),
            "seconds_per_frame_median": report.get("seconds_per_frame_median"), "error": error}


def _error_line(err: BaseException) -> str:
    """One line naming what went wrong (eetrack's own errors name the file or option)."""
    if isinstance(err, OSError) and err.filename is not None and err.strerror:
        text = f"{err.filename}: {err.strerror}"
    elif isinstance(err, ValueError | OSError):
        text = str(err)
    else:
        text = f"{type(err).__name__}: {err}"
    return " ".join(text.split())


def _write_summary(out: Path, trials: list[Trial], records: list[dict | None],
                   earlier: list[dict]) -> None:
    """``batch.json`` and ``batch.md``; trials still running or queued are ``pending``.

    ``earlier`` (rows of other folders from an earlier batch into ``out``) come first.
    """
    rows = earlier + [record or _record(trial, "pending")
                      for trial, record in zip(trials, records, strict=True)]
    counts = {s: sum(r["status"] == s for r in rows)
              for s in ("complete", "failed", "skipped", "pending", "earlier")}
    _replace(out / "batch.json", json.dumps({**counts, "trials": rows}, indent=2) + "\n")
    tally = ", ".join(f"{n} {s}" for s, n in counts.items()
                      if n or s not in ("pending", "earlier"))
    lines = ["# eetrack batch", "", f"{len(rows)} trial{'s' * (len(rows) != 1)}: {tally}.", "",
             "| sequence | config | status | mean error (mm) | s/frame (median) | s/frame (mean) "
             "| error |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = [r["sequence"], r["config"] or "", r["status"],
                 "" if r["mean_error_mm"] is None else f"{r['mean_error_mm']:.1f}",
                 "" if r.get("seconds_per_frame_median") is None
                 else f"{r['seconds_per_frame_median']:.3f}",
                 "" if r["seconds_per_frame"] is None else f"{r['seconds_per_frame']:.3f}",
                 r["error"] or ""]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    _replace(out / "batch.md", "\n".join(lines) + "\n")


def _replace(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file, so a reader never sees half of it."""
    write_text(path, text)


def _check_summaries(out: Path) -> None:
    """Refuse an ``out`` whose ``batch.json`` or ``batch.md`` are not an eetrack batch's.

    Both are rewritten during the batch; a user's files of those names are never replaced.
    """
    for name in ("batch.json", "batch.md"):
        path = out / name
        if not os.path.lexists(path):
            continue
        try:
            text = path.read_text(encoding="utf-8")
            mine = not path.is_symlink() and (
                text.startswith("# eetrack batch\n") if name == "batch.md" else
                "trials" in _as_dict(read_json(path, BatchError, text)))
        except (BatchError, OSError, UnicodeDecodeError):
            mine = False
        if not mine:
            raise BatchError(f"{path}: is not the summary of an eetrack batch; eetrack does not "
                             "replace it: choose another --out")


def _as_dict(value) -> dict:
    """``value`` if it is a dict, else an empty one."""
    return value if isinstance(value, dict) else {}
