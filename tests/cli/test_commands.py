"""The eetrack command: track/evaluate write and read the output folder; bad input is reported."""

import json

import numba
import numpy as np
import pytest

from eetrack.cli import build_parser, main
from eetrack.geometry.body import JOINT_NAMES
from eetrack.inference.methods import METHODS

QUICK = 'particles = 100\nlayers = 3\n[chamfer]\nedge_points = 40\n'


@pytest.fixture(scope="module")
def tracked(small_sequence, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    config = out / "quick.toml"
    config.write_text(QUICK)
    code = main(["track", str(small_sequence), "--out", str(out / "run"), "--frames", "2:9",
                 "--config", str(config), "--seed", "3"])
    assert code == 0
    return out / "run"


def test_track_writes_the_output_folder(tracked):
    with np.load(tracked / "joints.npz") as data:
        assert data["joints"].shape == (7, 15, 3)
        assert data["frames"].tolist() == list(range(2, 9))
        assert tuple(data["joint_names"]) == JOINT_NAMES
    report = json.loads((tracked / "report.json").read_text())
    assert report["method"] == "apf"
    assert report["configuration"]["particles"] == 100
    assert report["configuration"]["seed"] == 3  # command line over the file's default
    assert report["likelihood_evaluations_per_frame"] == 100 * 3 * 3
    assert report["threads"] == numba.get_num_threads()
    assert 0 < report["seconds_per_frame_median"] and 0 < report["seconds_first_frame"]
    assert report["pose_likelihood_evaluations_per_frame"] == 100 * 3 * 3
    assert report["limb_likelihood_evaluations_per_frame"] == 0
    assert set(report["per_joint_error_mm"]) == set(JOINT_NAMES)
    assert report["evaluated_frames"] == list(range(3, 9))  # the initial frame is not scored
    assert 0 < report["mean_error_mm"] < 150
    for figure in ("per_joint_error.png", "error_over_time.png"):
        assert (tracked / figure).stat().st_size > 1000
    assert list((tracked / "overlays").glob("*.png"))
    assert "particles = 100" in (tracked / "config.toml").read_text()


def test_evaluate_reproduces_the_report(tracked, small_sequence, capsys):
    assert main(["evaluate", str(tracked), str(small_sequence)]) == 0
    printed = json.loads(capsys.readouterr().out)
    report = json.loads((tracked / "report.json").read_text())
    assert printed["mean_error_mm"] == pytest.approx(report["mean_error_mm"])


@pytest.mark.parametrize("args, message", [
    (["track", "{missing}", "--out", "{out}"], "calibration.toml"),
    (["track", "{seq}", "--out", "{out}", "--frames", "5:6"], "at least 2"),
    (["track", "{seq}", "--out", "{out}", "--frames", "a:b"], "A:B"),
    (["track", "{seq}", "--out", "{out}", "--frames", "3"], "A:B"),
    (["track", "{seq}", "--out", "{out}", "--frames", "2:100000"], "the sequence has"),
    (["track", "{seq}", "--out", "{out}", "--frames=-10:5"], "none is negative"),
    (["track", "{seq}", "--out", "{out}", "--config", "{badconfig}"], "unknown configuration"),
    (["evaluate", "{out}", "{seq}"], "joints.npz"),
    (["demo", "--out", "{out}", "--frames", "1"], "whole number >= 2"),
])
def test_bad_input_gets_one_clear_message(args, message, small_sequence, tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("partcles = 10\n")
    (tmp_path / "missing").mkdir()
    values = {"missing": tmp_path / "missing", "out": tmp_path / "out", "seq": small_sequence,
              "badconfig": bad}
    code = main([a.format(**values) for a in args])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_a_demo_that_fails_leaves_no_folder(tmp_path, monkeypatch):
    from eetrack.synthetic import sequences

    def broken(path, **kwargs):
        (path / "images").mkdir(parents=True)  # something written, then the failure
        raise ValueError("no walk today")

    monkeypatch.setattr(sequences, "synthesize", broken)
    assert main(["demo", "--out", str(tmp_path / "demo")]) == 2
    assert not (tmp_path / "demo").exists()


def test_evaluate_refuses_an_output_of_other_cameras_and_init_without_truth(
        tracked, small_sequence, tmp_path, capsys):
    import shutil

    other = tmp_path / "other"
    shutil.copytree(tracked, other)
    report = json.loads((other / "report.json").read_text())
    (other / "report.json").write_text(json.dumps({**report, "cameras": ["a", "b", "c", "d"]}))
    assert main(["evaluate", str(other), str(small_sequence)]) == 2
    assert "was tracked with cameras ['a', 'b', 'c', 'd']" in capsys.readouterr().err
    bare = tmp_path / "bare"
    shutil.copytree(small_sequence, bare)
    (bare / "groundtruth.npz").unlink()
    assert main(["track", str(bare), "--out", str(tmp_path / "o"), "--init", "groundtruth"]) == 2
    assert "has no groundtruth.npz" in capsys.readouterr().err


def test_track_threads_sets_the_cores_and_the_report_says_so(tracked, small_sequence, tmp_path):
    before = numba.get_num_threads()
    try:
        assert main(["track", str(small_sequence), "--out", str(tmp_path / "one"), "--frames",
                     "2:9", "--config", str(tracked / "config.toml"), "--threads", "1",
                     "--no-figures"]) == 0
        assert numba.get_num_threads() == 1
    finally:
        numba.set_num_threads(before)
    report = json.loads((tmp_path / "one" / "report.json").read_text())
    assert report["threads"] == 1
    with np.load(tmp_path / "one" / "joints.npz") as one, np.load(tracked / "joints.npz") as all_:
        np.testing.assert_array_equal(one["joints"], all_["joints"])  # same bits on 1 core


@pytest.mark.parametrize("value", ["0", "-2", "1.5", "100000"])
def test_track_refuses_a_bad_thread_count(value, small_sequence, tmp_path, capsys):
    code = main(["track", str(small_sequence), "--out", str(tmp_path / "o"), "--threads", value])
    err = capsys.readouterr().err
    assert code == 2 and "--threads" in err and "NUMBA_NUM_THREADS" in err
    assert "Traceback" not in err and not (tmp_path / "o").exists()


@pytest.mark.parametrize("first, noted", [(30.0, True), (0.9, False), (6.0, False)])
def test_a_slow_first_frame_is_explained(first, noted, capsys, tmp_path):
    from eetrack.cli.commands import _print_report

    report = {"method": "apf", "frames": list(range(10)), "seconds_per_frame": 3.5,
              "seconds_first_frame": first, "seconds_per_frame_median": 0.8 if first != 6 else 2.0,
              "likelihood_evaluations_per_frame": 24000}
    _print_report(report, tmp_path)
    out = capsys.readouterr().out
    assert out.startswith("apf: 10 frames, 3.500 s/frame, 24000 likelihood evaluations/frame")
    assert ("first frame took" in out) == noted
    if noted:
        assert "30.0 s" in out and "0.800 s" in out and "numba" in out


@pytest.mark.parametrize("keypoints, hinted", [(None, True), ({"detector": "mediapipe"}, False)])
def test_a_run_without_keypoints_says_what_they_would_add(keypoints, hinted, capsys, tmp_path):
    from eetrack.cli.commands import _print_report

    report = {"method": "apf", "frames": list(range(10)), "seconds_per_frame": 0.5,
              "likelihood_evaluations_per_frame": 24000, "keypoints": keypoints}
    _print_report(report, tmp_path)
    out = capsys.readouterr().out
    assert ("no 2D keypoints" in out and "eetrack detect SEQ" in out) == hinted


def test_the_version_is_the_installed_packages(capsys):
    from importlib import metadata

    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"eetrack {metadata.version('eetrack')}"


def _subcommands(parser, prefix=()):
    """Every (sub)command path of the parser, e.g. ("humaneva", "convert")."""
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _subcommands(sub, (*prefix, name))
                yield (*prefix, name)


@pytest.mark.parametrize("command", sorted(set(_subcommands(build_parser()))))
def test_every_subcommand_has_help(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([*command, "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: eetrack " + " ".join(command))


def test_track_offers_every_method(capsys):
    with pytest.raises(SystemExit):
        main(["track", "--help"])
    out = capsys.readouterr().out
    assert all(m in out for m in METHODS) and "--appearance" in out


def test_the_public_api_resolves():
    import eetrack

    assert set(eetrack.__all__) <= set(dir(eetrack))
    for name in eetrack.__all__:
        assert getattr(eetrack, name) is not None, name
    with pytest.raises(AttributeError):
        eetrack.no_such_thing  # noqa: B018


def test_a_warning_during_a_progress_bar_gets_a_line_of_its_own(monkeypatch, capsys):
    # a warning written while a progress bar is on the terminal followed the bar on its line
    import sys
    import warnings

    from tqdm import tqdm

    import eetrack.cli as cli
    import eetrack.cli.parser as parser

    def command(args):
        with tqdm(total=3, file=sys.stderr, desc="detecting (C1)") as bar:
            bar.update()
            with warnings.catch_warnings():  # shown, not raised (the tests' setting)
                warnings.simplefilter("always")
                warnings.warn("a camera that never sees anybody", stacklevel=1)
            bar.update(2)

    monkeypatch.setattr(parser, "cmd_view", command)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)  # a terminal
    assert main(["view", "OUT"]) == 0
    err = capsys.readouterr().err
    # each piece a terminal shows from the start of a line (after a carriage return or a new
    # line): the warning's is the warning alone, not the bar's text followed by it
    said = [line for line in err.replace("\r", "\n").split("\n") if "warning:" in line]
    assert said == ["eetrack view: warning: a camera that never sees anybody"]
    assert warnings.showwarning is not cli._show_warning  # the command's own, then restored
