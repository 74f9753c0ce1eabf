"""Nothing of the user's lost, no link written through, no code run from a file (issue 34).

Every case compares a snapshot of the user's files (their bytes, and where links point) before
and after; where the input is wrong, the command exits 2 with one line naming the problem, and
where the refusal should come before any work, tracking is made to fail if it is reached.
"""

import csv
import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from eetrack.cli import main
from eetrack.inference import tracker
from eetrack.inference.tracker import TrackConfig
from eetrack.io.owned_folder import MARKER, claim_folder, mark_folder, seal_folder
from eetrack.io.safe_write import WriteError, atomic_path, copy_file, write_text
from eetrack.io.sequence import SequenceFolder
from eetrack.pipeline import run as pipeline_run
from eetrack.reporting.outputs import OutputError, check_output_folder, write_outputs

QUICK = "particles = 50\nlayers = 2\n[chamfer]\nedge_points = 30\n"


# ----------------------------------------------------------------------------------- helpers
def snapshot(root: Path) -> dict:
    """Every file, folder and link under ``root`` (hidden ones too): bytes, 'dir' or the link."""
    found = {}
    for path in sorted(Path(root).rglob("*")):
        rel = str(path.relative_to(root))
        if path.is_symlink():
            found[rel] = ("link", os.readlink(path))
        elif path.is_dir():
            found[rel] = "dir"
        else:
            found[rel] = path.read_bytes()
    return found


def cli(args, capsys) -> tuple[int, list[str]]:
    """Exit status and the non-empty lines of stderr; never a traceback."""
    code = main([str(a) for a in args])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, [line for line in err.splitlines() if line.strip()]


def user_folder(path: Path) -> Path:
    """A folder of a user's own files (a thesis and a data folder)."""
    (path / "data").mkdir(parents=True)
    (path / "thesis.tex").write_text("\\chapter{Results}\n")
    (path / "data" / "trial.csv").write_text("1,2,3\n")
    return path


def earlier_output(path: Path, *names: str, kind: str = "track") -> Path:
    """An earlier eetrack output folder: its marker, a report and ``names``, all listed."""
    path.mkdir(parents=True)
    mark_folder(path, kind)
    (path / "report.json").write_text(json.dumps({"method": "apf", "configuration": {},
                                                  "status": "complete"}))
    for name in names:
        (path / name).parent.mkdir(parents=True, exist_ok=True)
        (path / name).write_text(name)
    seal_folder(path)
    return path


@pytest.fixture
def paths(small_sequence, tmp_path):
    seq = tmp_path / "seq"
    shutil.copytree(small_sequence, seq)
    config = tmp_path / "quick.toml"
    config.write_text(QUICK)
    return SimpleNamespace(seq=seq, config=config, tmp=tmp_path)


def track_args(paths, out, *extra):
    return ["track", paths.seq, "--out", out, "--config", paths.config, "--frames", "0:3",
            "--no-figures", *extra]


@pytest.fixture
def no_tracking(monkeypatch):
    """Tracking fails if reached: the refusal must come before any work."""
    def refuse(*args, **kwargs):
        raise AssertionError("tracking started")
    monkeypatch.setattr(pipeline_run, "track", refuse)


@pytest.fixture(scope="module")
def result(small_sequence):
    """A short real tracking result of the small sequence."""
    config = TrackConfig(particles=50, layers=2, seed=1)
    with SequenceFolder.open(small_sequence) as seq:
        return config, tracker.track(seq, config, range(0, 3))


@pytest.fixture(scope="module")
def output(small_sequence, result, tmp_path_factory):
    """A complete output folder of that result."""
    out = tmp_path_factory.mktemp("output") / "run"
    with SequenceFolder.open(small_sequence) as seq:
        write_outputs(out, seq, result[0], result[1], figures=False)
    return out


# ---------------------------------------------------------------------- --out and --overwrite
@pytest.mark.parametrize("overwrite", [False, True])
def test_a_folder_of_the_users_is_never_replaced(paths, capsys, no_tracking, overwrite):
    out = user_folder(paths.tmp / "mine")
    before = snapshot(out)
    code, lines = cli(track_args(paths, out, *(["--overwrite"] if overwrite else [])), capsys)
    assert code == 2 and len(lines) == 1
    assert "not an eetrack output" in lines[0] and "--overwrite" not in lines[0]
    assert snapshot(out) == before


@pytest.mark.parametrize("where", ["sequence", "its parent"])
def test_out_may_not_be_the_sequence_or_hold_it(paths, capsys, no_tracking, where):
    out = paths.seq if where == "sequence" else paths.tmp
    before = snapshot(paths.tmp)
    code, lines = cli(track_args(paths, out, "--overwrite"), capsys)
    assert code == 2 and len(lines) == 1
    assert ("it is the input" if where == "sequence" else "it holds the input") in lines[0]
    assert snapshot(paths.tmp) == before


def test_out_may_not_be_the_working_folder(paths, capsys, no_tracking, monkeypatch):
    here = earlier_output(paths.tmp / "here")  # even an eetrack output: it is where we are
    (here / "notes.txt").write_text("mine")
    monkeypatch.chdir(here)
    before = snapshot(here)
    code, lines = cli(track_args(paths, ".", "--overwrite"), capsys)
    assert code == 2 and "the working folder" in lines[-1]
    assert snapshot(here) == before


def test_out_may_not_hold_the_working_folder(paths, capsys, no_tracking, monkeypatch):
    above = earlier_output(paths.tmp / "above")
    (above / "below").mkdir()
    monkeypatch.chdir(above / "below")
    before = snapshot(above)
    code, lines = cli(track_args(paths, above, "--overwrite"), capsys)
    assert code == 2 and "it holds the working folder" in lines[-1]
    assert snapshot(above) == before


def test_out_may_not_be_the_home_folder(paths, capsys, no_tracking, monkeypatch):
    home = earlier_output(paths.tmp / "home")
    monkeypatch.setenv("HOME", str(home))
    before = snapshot(home)
    code, lines = cli(track_args(paths, home, "--overwrite"), capsys)
    assert code == 2 and "the home folder" in lines[-1]
    assert snapshot(home) == before


def test_out_may_not_hold_the_keypoints_given(paths, capsys, no_tracking):
    out = earlier_output(paths.tmp / "old")
    (out / "kp.npz").write_bytes(b"keypoints")
    before = snapshot(out)
    code, lines = cli(track_args(paths, out, "--overwrite", "--keypoints", out / "kp.npz"),
                      capsys)
    assert code == 2 and "it holds the input" in lines[-1]
    assert snapshot(out) == before


def test_an_earlier_output_needs_overwrite_and_the_message_says_so(paths, capsys, no_tracking):
    out = earlier_output(paths.tmp / "old")
    before = snapshot(out)
    code, lines = cli(track_args(paths, out), capsys)
    assert code == 2 and len(lines) == 1 and "pass --overwrite" in lines[0]
    assert snapshot(out) == before


def test_a_symlinked_out_is_refused_and_its_target_kept(paths, capsys, no_tracking):
    target = earlier_output(paths.tmp / "target")
    link = paths.tmp / "link"
    link.symlink_to(target)
    before = snapshot(paths.tmp)
    code, lines = cli(track_args(paths, link, "--overwrite"), capsys)
    assert code == 2 and "symbolic link" in lines[-1]
    assert snapshot(paths.tmp) == before


def test_an_out_too_long_for_the_temporary_names_fails_before_tracking(paths, capsys,
                                                                        no_tracking):
    out = paths.tmp / ("r" * 240)  # fits NAME_MAX alone, not with ".partial-XXXXXXXX"
    code, lines = cli(track_args(paths, out), capsys)
    assert code == 2 and len(lines) == 1 and "too long" in lines[0]
    assert not out.exists()


def test_an_out_below_a_file_is_refused(paths, capsys, no_tracking):
    (paths.tmp / "file").write_text("x")
    code, lines = cli(track_args(paths, paths.tmp / "file" / "out"), capsys)
    assert code == 2 and "is a file" in lines[-1]
    assert (paths.tmp / "file").read_text() == "x"


def test_a_second_run_into_a_locked_out_refuses(paths, capsys, no_tracking):
    out = paths.tmp / "out"
    first = claim_folder(out)  # a run in progress
    try:
        code, lines = cli(track_args(paths, out), capsys)
    finally:
        first.release()
    assert code == 2 and "another eetrack run" in lines[-1]
    assert not out.exists()


def test_overwrite_replaces_an_earlier_output_and_leaves_nothing_beside(small_sequence, result,
                                                                        tmp_path):
    out = earlier_output(tmp_path / "run", "old.txt")
    check_output_folder(out, overwrite=True)
    with SequenceFolder.open(small_sequence) as seq:
        write_outputs(out, seq, result[0], result[1], figures=False)
    assert not (out / "old.txt").exists()
    assert json.loads((out / "report.json").read_text())["status"] == "complete"
    assert (out / MARKER).is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no .old, .partial or .lock


@pytest.mark.parametrize("saved", ["notes.txt", "analysis/a.csv", "figures/old.png"])
def test_overwrite_refuses_an_earlier_output_holding_a_users_file(paths, capsys, no_tracking,
                                                                   saved):
    """--overwrite replaces an output only when every entry in it is eetrack's own."""
    out = earlier_output(paths.tmp / "old", "figures/a.png")
    (out / saved).parent.mkdir(parents=True, exist_ok=True)
    (out / saved).write_text("the user's")
    before = snapshot(out)
    code, lines = cli(track_args(paths, out, "--overwrite"), capsys)
    first = saved.split("/")[0] if saved.startswith("analysis") else saved
    assert code == 2 and len(lines) == 1 and f"holds {first}" in lines[0], lines
    assert "did not write" in lines[0] and snapshot(out) == before


def test_overwrite_refuses_an_output_that_lists_no_files(paths, capsys, no_tracking):
    """An output of an earlier eetrack (no list of its files) is not replaced: it cannot tell."""
    out = paths.tmp / "legacy"
    out.mkdir()
    (out / "report.json").write_text(json.dumps({"method": "apf", "configuration": {}}))
    (out / "notes.txt").write_text("mine")
    before = snapshot(out)
    code, lines = cli(track_args(paths, out, "--overwrite"), capsys)
    assert code == 2 and "does not list its files" in lines[0] and snapshot(out) == before


def test_an_exported_file_is_listed_and_replaced_with_the_output(output, tmp_path, capsys):
    """Exports into an output folder are eetrack's: the folder can still be replaced."""
    from eetrack.io.owned_folder import foreign_entries

    run = tmp_path / "run"
    shutil.copytree(output, run, symlinks=True)
    assert foreign_entries(run) == []
    for fmt in ("trc", "csv"):
        assert cli(["export", run, "--format", fmt], capsys)[0] == 0
    assert foreign_entries(run) == []  # joints.trc and joints.csv are listed
    (run / "mine.txt").write_text("mine")
    assert foreign_entries(run) == ["mine.txt"]


def test_entries_of_an_output_inside_an_output_are_judged_by_its_own_list(tmp_path):
    """A demo's run folders are outputs of their own: what is exported into them later counts."""
    from eetrack.io.owned_folder import foreign_entries, note_written

    demo = tmp_path / "demo"
    demo.mkdir()
    mark_folder(demo, "demo")
    earlier_output(demo / "track_apf", "overlays/a.png")
    seal_folder(demo)
    (demo / "track_apf" / "joints.trc").write_text("exported")
    assert foreign_entries(demo) == ["track_apf/joints.trc"]
    note_written(demo / "track_apf" / "joints.trc")
    assert foreign_entries(demo) == []
    (demo / "track_apf" / "overlays" / "mine.txt").write_text("mine")
    assert foreign_entries(demo) == ["track_apf/overlays/mine.txt"]


def test_a_file_saved_into_out_during_the_run_is_kept(small_sequence, result, tmp_path,
                                                      monkeypatch):
    from eetrack.reporting import outputs

    out = tmp_path / "run"
    out.mkdir()
    check_output_folder(out)
    real = outputs.write_files

    def meanwhile(*args, **kwargs):  # the user saves a file into the empty --out
        (out / "mine.txt").write_text("mine")
        return real(*args, **kwargs)

    monkeypatch.setattr(outputs, "write_files", meanwhile)
    with SequenceFolder.open(small_sequence) as seq, pytest.raises(WriteError) as err:
        write_outputs(out, seq, result[0], result[1], figures=False)
    assert snapshot(out) == {"mine.txt": b"mine"}
    kept = Path(str(err.value).rsplit("the new results are in ", 1)[1])
    assert json.loads((kept / "report.json").read_text())["status"] == "complete"


def test_an_earlier_output_changed_during_the_run_is_kept(small_sequence, result, tmp_path,
                                                          monkeypatch):

    out = earlier_output(tmp_path / "run")
    check_output_folder(out, overwrite=True)
    (out / "added.txt").write_text("added while tracking")
    before = snapshot(out)
    with SequenceFolder.open(small_sequence) as seq, pytest.raises(WriteError, match="changed"):
        write_outputs(out, seq, result[0], result[1], figures=False)
    assert snapshot(out) == before


def test_write_outputs_alone_never_replaces_a_users_folder(small_sequence, result, tmp_path):
    out = user_folder(tmp_path / "mine")
    before = snapshot(out)
    with SequenceFolder.open(small_sequence) as seq, pytest.raises(OutputError):
        write_outputs(out, seq, result[0], result[1], figures=False)
    assert snapshot(out) == before


def test_a_full_disk_while_writing_the_output_names_the_folder(small_sequence, result, tmp_path,
                                                               monkeypatch):
    from eetrack.reporting import outputs

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(outputs.np, "savez", full)
    out = tmp_path / "run"
    with SequenceFolder.open(small_sequence) as seq, pytest.raises(OutputError) as err:
        write_outputs(out, seq, result[0], result[1], figures=False)
    assert str(out) in str(err.value) and "No space left" in str(err.value)
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------- demo, synth, batch, import
def test_demo_overwrite_refuses_a_users_folder(tmp_path, capsys, monkeypatch):
    from eetrack.synthetic import sequences

    monkeypatch.setattr(sequences, "synthesize", lambda *a, **k: pytest.fail("demo ran"))
    out = user_folder(tmp_path / "mine")
    before = snapshot(out)
    code, lines = cli(["demo", "--out", out, "--overwrite"], capsys)
    assert code == 2 and "not an eetrack output" in lines[-1]
    assert snapshot(out) == before


def test_a_failed_demo_puts_the_earlier_demo_back(tmp_path, capsys, monkeypatch):
    from eetrack.synthetic import sequences

    def broken(path, **kwargs):
        Path(path).mkdir(parents=True)
        raise ValueError("no walk today")

    monkeypatch.setattr(sequences, "synthesize", broken)
    out = earlier_output(tmp_path / "demo", kind="demo")
    (out / "track_apf").mkdir()
    (out / "track_apf" / "report.json").write_text("{}")
    before = snapshot(tmp_path)
    code, _ = cli(["demo", "--out", out, "--overwrite"], capsys)
    assert code == 2
    assert snapshot(tmp_path) == before


def test_overwrite_never_replaces_a_sequence_folder_eetrack_made(paths, capsys, no_tracking,
                                                                   tmp_path):
    """A synthesized (or imported) sequence carries eetrack's marker and lists its files, and a
    user's new calibration.toml replaces a listed file: a tracking run into it with
    --overwrite is refused before any work, and so is a demo into a tracking output."""
    sequence = tmp_path / "made"
    assert cli(["synth", "--out", sequence, "--frames", "2", "--size", "64x48"], capsys)[0] == 0
    (sequence / "calibration.toml").write_text((sequence / "calibration.toml").read_text())
    before = snapshot(sequence)
    code, lines = cli(track_args(paths, sequence, "--overwrite"), capsys)
    assert code == 2 and ("is an eetrack sequence folder, and this command replaces only its own "
                          "(track)") in lines[-1]
    assert snapshot(sequence) == before
    run = earlier_output(tmp_path / "run")
    before = snapshot(run)
    code, lines = cli(["demo", "--out", run, "--overwrite"], capsys)
    assert code == 2 and ("is an eetrack track folder, and this command replaces only its own "
                          "(demo)") in lines[-1]
    assert snapshot(run) == before


def test_an_interrupted_synth_leaves_no_sequence(tmp_path, capsys, monkeypatch):
    from eetrack.synthetic import sequences

    real, calls = sequences.render_frame, []

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 4:  # Ctrl-C in the second frame
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(sequences, "render_frame", interrupted)
    code, _ = cli(["synth", "--out", tmp_path / "walk", "--frames", "3", "--size", "64x48"],
                  capsys)
    assert code == 130
    assert list(tmp_path.iterdir()) == []  # no sequence, no hidden partial one


def test_synth_refuses_a_users_folder(tmp_path, capsys):
    out = user_folder(tmp_path / "mine")
    before = snapshot(out)
    code, lines = cli(["synth", "--out", out, "--frames", "2", "--size", "64x48"], capsys)
    assert code == 2 and "not an eetrack output" in lines[-1]
    assert snapshot(out) == before


@pytest.mark.parametrize("name", ["batch.md", "batch.json"])
def test_batch_keeps_a_users_summary_file(paths, capsys, name):
    out = paths.tmp / "batch"
    out.mkdir()
    (out / name).write_text("# my own notes\n" if name == "batch.md" else '{"mine": 1}')
    before = snapshot(out)
    code, lines = cli(["batch", paths.seq, "--out", out, "--frames", "0:3", "--workers", "1"],
                      capsys)
    assert code == 2 and name in lines[-1] and "not the summary of an eetrack batch" in lines[-1]
    assert snapshot(out) == before


def test_batch_with_a_malformed_scheduler_is_one_line(paths, capsys):
    code, lines = cli(["batch", paths.seq, "--out", paths.tmp / "b", "--frames", "0:3",
                       "--scheduler", "tcp://localhost"], capsys)
    assert code == 2 and lines[-1].startswith("eetrack batch: error: --scheduler tcp://localhost")
    assert "internal error" not in lines[-1] and "host:8786" in lines[-1]


def _pose2sim_project(data: Path, root: Path) -> Path:
    """A Pose2Sim trial folder of links to the shared real trial."""
    for sub in ("calibration", "videos", "pose"):
        (root / sub).mkdir(parents=True)
    (root / "calibration" / "Calib.qca.txt").symlink_to(data / "calibration" / "Calib.qca.txt")
    for video in sorted((data / "videos").glob("*.mp4")):
        (root / "videos" / video.name).symlink_to(video)
    for folder in sorted((data / "reference" / "openpose-2d").iterdir()):
        (root / "pose" / folder.name).symlink_to(folder)
    return root


@pytest.fixture
def project(shared_data, tmp_path):
    data = shared_data / "pose2sim-balancing"
    if not (data / "videos").is_dir():
        pytest.skip("the Pose2Sim trial is not in the shared data")
    return _pose2sim_project(data, tmp_path / "project")


def test_import_leaves_a_partial_folder_it_did_not_make(project, tmp_path, capsys):
    partial = tmp_path / ".seq.partial"
    partial.mkdir()
    (partial / "precious.txt").write_text("not eetrack's")
    before = snapshot(partial)
    code, _ = cli(["import", "pose2sim", project, "--out", tmp_path / "seq", "--link"], capsys)
    assert code == 0 and (tmp_path / "seq" / "calibration.toml").is_file()
    assert snapshot(partial) == before


def test_import_does_not_copy_through_a_link_to_a_device(project, tmp_path, capsys):
    video = project / "videos" / "cam01.mp4"
    video.unlink()
    video.symlink_to("/dev/zero")
    code, lines = cli(["import", "pose2sim", project, "--out", tmp_path / "seq"], capsys)
    assert code == 2 and len(lines) == 1 and "cam01.mp4" in lines[0]
    assert "not a regular file" in lines[0]
    assert not (tmp_path / "seq").exists()


def test_import_refuses_a_users_folder(project, tmp_path, capsys):
    out = user_folder(tmp_path / "mine")
    before = snapshot(out)
    code, lines = cli(["import", "pose2sim", project, "--out", out, "--link"], capsys)
    assert code == 2 and str(out) in lines[-1]
    assert snapshot(out) == before


# ------------------------------------------------------------------------------------ exports
@pytest.mark.parametrize("fmt", ["trc", "csv", "bvh", "c3d"])
def test_export_does_not_write_through_a_link(output, tmp_path, capsys, fmt):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    link = tmp_path / f"joints.{fmt}"
    link.symlink_to(victim)
    before = snapshot(tmp_path)
    code, lines = cli(["export", output, "--format", fmt, "--out", link], capsys)
    assert code == 2 and len(lines) == 1 and "symbolic link" in lines[0]
    assert snapshot(tmp_path) == before


def test_export_file_too_large_names_the_file_and_keeps_the_old(output, tmp_path, capsys,
                                                                monkeypatch):
    target = tmp_path / "joints.csv"
    target.write_text("the previous export\n")
    real = csv.writer

    class Limited:
        def __init__(self, f):
            self.writer, self.rows = real(f), 0

        def writerow(self, row):
            self.rows += 1
            if self.rows == 2:
                raise OSError(errno.EFBIG, os.strerror(errno.EFBIG))
            self.writer.writerow(row)

    monkeypatch.setattr(csv, "writer", Limited)
    code, lines = cli(["export", output, "--format", "csv", "--out", target, "--overwrite"],
                      capsys)
    assert code == 2 and len(lines) == 1
    assert str(target) in lines[0] and "File too large" in lines[0]
    assert snapshot(tmp_path) == {"joints.csv": b"the previous export\n"}  # no temporary left


@pytest.mark.parametrize("fmt", ["trc", "video"])
def test_export_keeps_a_users_file_without_overwrite(output, tmp_path, capsys, fmt):
    target = tmp_path / ("notes.trc" if fmt == "trc" else "holiday.mp4")
    target.write_bytes(b"the user's own file")
    code, lines = cli(["export", output, "--format", fmt, "--out", target], capsys)
    assert code == 2 and len(lines) == 1 and "pass --overwrite" in lines[0]
    assert snapshot(tmp_path) == {target.name: b"the user's own file"}
    if fmt == "trc":  # with the user's word it is replaced, atomically
        assert cli(["export", output, "--format", fmt, "--out", target, "--overwrite"],
                   capsys)[0] == 0
        assert target.read_bytes().startswith(b"PathFileType")


def test_out_may_not_hold_the_configuration_file(paths, capsys, no_tracking):
    out = earlier_output(paths.tmp / "old")
    config = out / "mine.toml"
    config.write_text(QUICK)
    before = snapshot(out)
    code, lines = cli(["track", paths.seq, "--out", out, "--config", config, "--frames", "0:3",
                       "--overwrite"], capsys)
    assert code == 2 and "it holds the input" in lines[-1] and "mine.toml" in lines[-1]
    assert snapshot(out) == before


def test_a_video_cut_by_a_full_disk_is_an_error_not_wrote(output, tmp_path, capsys, monkeypatch):
    real = cv2.VideoWriter

    class FullDisk:  # OpenCV's writer reports nothing when the disk is full
        def __init__(self, *args):
            self.writer = real(*args)

        def isOpened(self):
            return self.writer.isOpened()

        def write(self, frame):
            pass

        def release(self):
            self.writer.release()

    monkeypatch.setattr(cv2, "VideoWriter", FullDisk)
    code, lines = cli(["export", output, "--format", "video", "--out", tmp_path / "o.mp4"],
                      capsys)
    assert code == 2 and "readable frames of 3" in lines[-1]
    assert list(tmp_path.iterdir()) == []


def test_a_video_over_a_sequence_of_another_calibration_is_refused(output, paths, capsys):
    calibration = paths.seq / "calibration.toml"
    calibration.write_text(calibration.read_text().replace("[", "# recalibrated\n[", 1))
    code, lines = cli(["export", output, "--format", "video", "--sequence", paths.seq,
                       "--out", paths.tmp / "o.mp4"], capsys)
    assert code == 2 and "another calibration" in lines[-1]
    assert not (paths.tmp / "o.mp4").exists()


def test_a_video_over_a_sequence_of_other_cameras_is_refused(output, tmp_path, capsys):
    from eetrack.synthetic.sequences import synthesize

    other = synthesize(tmp_path / "other", n_frames=4, n_cameras=2, seed=3, size=(64, 48))
    code, lines = cli(["export", output, "--format", "video", "--sequence", other,
                       "--out", tmp_path / "o.mp4"], capsys)
    assert code == 2 and len(lines) == 1 and "another" in lines[0]  # sequence or calibration
    assert not (tmp_path / "o.mp4").exists()


def _crafted_npz(path: Path, name: str) -> None:
    """An .npz whose array header declares (2**40, 15, 3) floats, 8 TiB, in a few bytes."""
    import io
    import zipfile

    buf = io.BytesIO()
    header = np.lib.format.header_data_from_array_1_0(np.zeros((1, 15, 3)))
    header["shape"] = (2**40, 15, 3)
    np.lib.format.write_array_header_1_0(buf, header)
    buf.write(b"\0" * 64)
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr(f"{name}.npy", buf.getvalue())
        archive.writestr("frames.npy", b"")


@pytest.mark.parametrize("command", ["export", "evaluate"])
def test_a_crafted_joints_npz_is_one_line_not_a_memory_error(output, small_sequence, tmp_path,
                                                             capsys, command):
    crafted = tmp_path / "run"
    shutil.copytree(output, crafted)
    _crafted_npz(crafted / "joints.npz", "joints")
    args = (["export", crafted, "--format", "trc", "--out", tmp_path / "j.trc"]
            if command == "export" else ["evaluate", crafted, small_sequence])
    code, lines = cli(args, capsys)
    assert code == 2 and len(lines) == 1
    assert "joints.npz" in lines[0] and "declares shape" in lines[0]
    assert "MemoryError" not in lines[0]


def test_a_deeply_nested_report_is_one_line_naming_it(output, tmp_path, capsys):
    crafted = tmp_path / "run"
    shutil.copytree(output, crafted)
    (crafted / "report.json").write_text("[" * 100000 + "]" * 100000)
    code, lines = cli(["export", crafted, "--format", "trc", "--out", tmp_path / "j.trc"],
                      capsys)
    assert code == 2 and len(lines) == 1
    assert "report.json" in lines[0] and "nested too deeply" in lines[0]


def test_train_prior_refuses_a_link_before_reading_anything(tmp_path, capsys):
    victim = tmp_path / "victim.npz"
    victim.write_bytes(b"keep")
    (tmp_path / "prior.npz").symlink_to(victim)
    code, lines = cli(["train-prior", tmp_path / "missing.bvh", "--out", tmp_path / "prior.npz"],
                      capsys)
    assert code == 2 and "symbolic link" in lines[-1]
    assert victim.read_bytes() == b"keep"


# --------------------------------------------------------------------------------- safe_write
def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "prior.npz"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("interrupted")
    assert snapshot(tmp_path) == {"prior.npz": b"old"}


def test_writes_never_open_a_planted_name(tmp_path):
    victim = tmp_path / "victim"
    victim.write_text("keep")
    for name in (".out.txt.tmp", ".out.txt.partial", ".out.txt.0.tmp"):  # predictable names
        (tmp_path / name).symlink_to(victim)
    write_text(tmp_path / "out.txt", "new")
    assert (tmp_path / "out.txt").read_text() == "new" and not (tmp_path / "out.txt").is_symlink()
    assert victim.read_text() == "keep"


def test_a_link_planted_while_writing_is_replaced_not_followed(tmp_path):
    victim = tmp_path / "victim"
    victim.write_text("keep")
    with atomic_path(tmp_path / "out.txt") as tmp:
        tmp.write_text("new")
        (tmp_path / "out.txt").symlink_to(victim)
    assert (tmp_path / "out.txt").read_text() == "new" and victim.read_text() == "keep"


def test_copy_file_refuses_a_pipe_and_a_folder(tmp_path):
    os.mkfifo(tmp_path / "pipe")
    (tmp_path / "folder").mkdir()
    for source in ("pipe", "folder"):
        link = tmp_path / f"{source}.mp4"
        link.symlink_to(tmp_path / source)
        with pytest.raises(WriteError, match="regular file"):
            copy_file(link, tmp_path / "copy.mp4")
    assert not (tmp_path / "copy.mp4").exists()


# ------------------------------------------------------------------------ keypoints and report
def test_keypoints_of_another_sequence_name_the_keypoint_file(paths, capsys, no_tracking):
    from eetrack.io.keypoint_layouts import LAYOUTS
    from eetrack.io.keypoints import Keypoints2D, save_keypoints

    names = LAYOUTS["coco_17"]
    with SequenceFolder.open(paths.seq) as seq:
        cameras, T = tuple(seq.camera_names), seq.n_frames
    kp = Keypoints2D(np.zeros((T - 4, len(cameras), 1, len(names), 2)),
                     np.ones((T - 4, len(cameras), 1, len(names))), "coco_17", names, cameras,
                     "test")
    save_keypoints(paths.tmp / "kp.npz", kp)
    code, lines = cli(track_args(paths, paths.tmp / "out", "--keypoints", paths.tmp / "kp.npz"),
                      capsys)
    assert code == 2 and len(lines) == 1
    assert str(paths.tmp / "kp.npz") in lines[0] and f"{T - 4} frames" in lines[0]


def test_lost_frames_are_said_on_the_console(capsys, tmp_path):
    from eetrack.cli.commands import _print_report

    report = {"method": "apf", "frames": [0, 1, 2, 3], "seconds_per_frame": 0.1,
              "likelihood_evaluations_per_frame": 10.0, "lost_frames": [2, 3],
              "configuration": {"recovery": {"lost_mm": 60.0}}}
    _print_report(report, tmp_path)
    printed = capsys.readouterr().out
    assert "more than 60 mm from the triangulated keypoints in 2 frames (2, 3)" in printed


def test_a_late_start_is_said_on_the_console(capsys, tmp_path):
    from eetrack.cli.commands import _print_report

    report = {"method": "apf", "frames": [4, 5, 6, 7, 8], "seconds_per_frame": 0.1,
              "likelihood_evaluations_per_frame": 10.0, "start": {"frame": 6}}
    _print_report(report, tmp_path)
    assert ("frames 4-5 have no keypoints that triangulate the pelvis, hips and thorax: the run "
            "started at frame 6" in capsys.readouterr().out)
    _print_report({**report, "start": {"frame": 5}}, tmp_path)
    assert "frame 4 has no keypoints" in capsys.readouterr().out
    _print_report({**report, "start": {"frame": 4}}, tmp_path)
    assert "started at frame" not in capsys.readouterr().out


def test_batch_never_writes_into_a_sequence_folder(paths, capsys):
    before = snapshot(paths.tmp)
    code, lines = cli(["batch", paths.seq, "--out", paths.seq, "--frames", "0:3", "--workers",
                       "1"], capsys)
    assert code == 2 and "is the sequence folder" in lines[-1]
    assert snapshot(paths.tmp) == before


def test_a_batch_trial_folder_that_is_the_sequence_is_left_alone(paths):
    from eetrack.pipeline.batch import Trial, run_trial

    before = snapshot(paths.seq)
    row = run_trial(Trial(paths.seq, TrackConfig(particles=50, layers=2)), paths.seq)
    assert row["status"] == "failed" and "it is the input" in row["error"]
    assert snapshot(paths.seq) == before


def test_keypoints_that_disagree_with_the_start_are_said(capsys, tmp_path):
    from eetrack.cli.commands import _print_report

    report = {"method": "apf", "frames": [0, 1, 2, 3], "seconds_per_frame": 0.1,
              "likelihood_evaluations_per_frame": 10.0, "lost_frames": [], "start": {"frame": 0},
              "keypoint_disagreement_mm": [None, 700.0, 20.0],  # frames 1, 2, 3
              "configuration": {"recovery": {"lost_mm": 250.0}}}
    _print_report(report, tmp_path)
    assert "disagree with the tracked pose by 700 mm at frame 2" in capsys.readouterr().out
    report["start"]["frame"] = 2  # tracked forward from frame 2 and back: 0, 1, 3
    _print_report(report, tmp_path)
    assert "by 700 mm at frame 1" in capsys.readouterr().out
    report["keypoint_disagreement_mm"] = [30.0, 20.0, 10.0]
    _print_report(report, tmp_path)
    assert "disagree with" not in capsys.readouterr().out


@pytest.mark.parametrize("planted", ["file", "link"])
def test_a_planted_lock_name_is_neither_used_nor_removed(paths, capsys, no_tracking, planted):
    victim = paths.tmp / "victim.txt"
    victim.write_text("keep")
    lock = paths.tmp / ".out.lock"
    if planted == "file":
        lock.write_text("the user's own notes")
    else:
        lock.symlink_to(victim)
    before = snapshot(paths.tmp)
    code, lines = cli(track_args(paths, paths.tmp / "out"), capsys)
    assert code == 2 and len(lines) == 1 and ".out.lock" in lines[0]
    assert snapshot(paths.tmp) == before


def test_the_longest_out_the_check_allows_fits_every_derived_name(tmp_path):
    from eetrack.inference.checkpoint import Checkpoint

    longest = os.pathconf(tmp_path, "PC_NAME_MAX") - 32
    out = tmp_path / ("x" * longest)
    claim = claim_folder(out)
    try:
        work = claim.new_folder()
        Checkpoint(tmp_path / f".{out.name}.checkpoint", "a").save({"x": 1})
        write_text(work / "report.json", "{}")
        claim.put_in_place(work)
    finally:
        claim.release()
    assert (out / "report.json").is_file()
    with pytest.raises(WriteError, match="too long"):
        claim_folder(tmp_path / ("x" * (longest + 1)))


def test_a_run_that_fails_releases_its_lock(paths, capsys, monkeypatch):
    def broken(*args, **kwargs):
        raise ValueError("broken run")

    monkeypatch.setattr(pipeline_run, "track", broken)
    code, _ = cli(track_args(paths, paths.tmp / "out"), capsys)
    assert code == 2
    assert not (paths.tmp / ".out.lock").exists() and not (paths.tmp / "out").exists()
    claim_folder(paths.tmp / "out").release()  # free for the next run


@pytest.mark.parametrize("fmt", ["trc", "video"])
def test_export_never_writes_into_the_sequence_folder(output, paths, capsys, fmt):
    target = paths.seq / ("overlay.mp4" if fmt == "video" else "joints.trc")
    before = snapshot(paths.seq)
    with pytest.warns(UserWarning, match="was tracked on"):  # a copy of the tracked sequence
        code, lines = cli(["export", output, "--format", fmt, "--sequence", paths.seq, "--out",
                           target, "--overwrite"], capsys)
    assert code == 2 and len(lines) == 1 and "the input" in lines[0]
    assert snapshot(paths.seq) == before


def test_export_into_an_output_folder_inside_the_sequence_still_works(output, paths, capsys):
    run = paths.seq / "run"
    shutil.copytree(output, run)
    with pytest.warns(UserWarning, match="was tracked on"):  # a copy of the tracked sequence
        code, _ = cli(["export", run, "--format", "trc", "--sequence", paths.seq], capsys)
    assert code == 0 and (run / "joints.trc").is_file()


def test_train_prior_never_writes_over_its_mocap(tmp_path, capsys):
    mocap = tmp_path / "walk.npz"  # a mocap file named like a prior
    mocap.write_bytes(b"the user's capture")
    code, lines = cli(["train-prior", mocap, "--out", mocap], capsys)
    assert code == 2 and "the input" in lines[-1]
    assert mocap.read_bytes() == b"the user's capture"


def test_evaluate_refuses_a_sequence_of_another_calibration(output, paths, capsys):
    calibration = paths.seq / "calibration.toml"
    calibration.write_text(calibration.read_text().replace("[", "# recalibrated\n[", 1))
    code, lines = cli(["evaluate", output, paths.seq], capsys)
    assert code == 2 and len(lines) == 1 and "another calibration" in lines[0]


def test_evaluate_against_another_take_of_the_same_rig_warns(output, paths, capsys):
    other = shutil.copytree(paths.seq, paths.seq.parent / "another_take")  # same calibration
    with pytest.warns(UserWarning, match=r"was tracked on .*, not on .*another_take"):
        code, _ = cli(["evaluate", output, other], capsys)
    assert code == 0  # a moved or copied sequence is still scored


def test_a_reader_that_closes_the_pipe_early_is_no_error(output, paths):
    """``eetrack evaluate OUT SEQ | head -1``: the reader is gone before the result is printed."""
    child = subprocess.Popen(
        [sys.executable, "-c", "import sys; from eetrack.cli import main; sys.exit(main())",
         "evaluate", str(output), str(paths.seq)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    child.stdout.close()  # before eetrack has imported anything: its print meets no reader
    with child.stderr:
        err = child.stderr.read().decode()
    assert child.wait(timeout=120) == 0 and "error" not in err, err


def test_export_trc_with_the_sequence_of_another_calibration_is_refused(output, paths, capsys):
    calibration = paths.seq / "calibration.toml"
    calibration.write_text(calibration.read_text().replace("[", "# recalibrated\n[", 1))
    code, lines = cli(["export", output, "--format", "trc", "--sequence", paths.seq, "--out",
                       paths.tmp / "j.trc"], capsys)
    assert code == 2 and len(lines) == 1 and "another calibration" in lines[0]
    assert not (paths.tmp / "j.trc").exists()


def test_a_link_inside_an_earlier_output_is_not_followed_when_it_is_replaced(
        small_sequence, result, tmp_path):
    mine = user_folder(tmp_path / "mine")
    out = earlier_output(tmp_path / "run")
    (out / "data").symlink_to(mine)  # the earlier output linked to the user's data
    seal_folder(out)  # listed as the output's own
    before = snapshot(mine)
    check_output_folder(out, overwrite=True)
    with SequenceFolder.open(small_sequence) as seq:
        write_outputs(out, seq, result[0], result[1], figures=False)
    assert not (out / "data").exists() and snapshot(mine) == before


def test_the_old_output_is_deleted_only_after_the_new_one_is_in_place(small_sequence, result,
                                                                     tmp_path, monkeypatch):
    from eetrack.io import owned_folder

    out = earlier_output(tmp_path / "run")
    before = snapshot(out)
    real, calls = os.rename, []

    def failing(source, target):
        calls.append((source, target))
        if Path(source).name.startswith(".run.partial-"):  # the new folder cannot be moved in
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        return real(source, target)

    check_output_folder(out, overwrite=True)
    monkeypatch.setattr(owned_folder.os, "rename", failing)
    with SequenceFolder.open(small_sequence) as seq, pytest.raises(WriteError) as err:
        write_outputs(out, seq, result[0], result[1], figures=False)
    assert snapshot(out) == before  # moved aside, and back
    kept = Path(str(err.value).rsplit("the new results are in ", 1)[1])
    assert json.loads((kept / "report.json").read_text())["status"] == "complete"
