"""eetrack batch: many tracking runs on a Dask cluster, each the same as one `eetrack track`."""

import json

import numpy as np
import pytest
from distributed import LocalCluster

from eetrack.cli import main
from eetrack.inference.tracker import TrackConfig
from eetrack.pipeline.batch import BatchError, plan_trials

QUICK = "particles = 60\nlayers = 2\n[chamfer]\nedge_points = 30\n"
CONFIGS = {"apf": QUICK, "pf": 'method = "pf"\n' + QUICK}
RUN = ["--frames", "2:5", "--seed", "3", "--no-figures"]


def joints(folder):
    with np.load(folder / "joints.npz") as data:
        return data["joints"]


def trials(out):
    return [(r["folder"], r["status"]) for r in json.loads((out / "batch.json").read_text())
            ["trials"]]


@pytest.fixture(scope="module")
def configs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("configs")
    for name, text in CONFIGS.items():
        (folder / f"{name}.toml").write_text(text)
    return folder


@pytest.fixture(scope="module")
def single(small_sequence, configs, tmp_path_factory):
    """The joints of one `eetrack track` run under each configuration."""
    out = tmp_path_factory.mktemp("single")
    for name in CONFIGS:
        assert main(["track", str(small_sequence), "--out", str(out / name),
                     "--config", str(configs / f"{name}.toml"), *RUN]) == 0
    return {name: joints(out / name) for name in CONFIGS}


@pytest.fixture(scope="module")
def scheduler():
    """The address of a scheduler and one worker running in this process, on 127.0.0.1."""
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp",
                      host="127.0.0.1", dashboard_address=None) as cluster:
        yield cluster.scheduler_address


def test_local_workers_give_the_joints_of_a_single_run(small_sequence, configs, single,
                                                       tmp_path, capsys):
    out = tmp_path / "batch"
    assert main(["batch", str(small_sequence), "--out", str(out), "--workers", "1",
                 "--configs", str(configs / "apf.toml"), *RUN]) == 0
    assert trials(out) == [("walk__apf", "complete")]
    assert np.array_equal(joints(out / "walk__apf"), single["apf"])
    report = json.loads((out / "walk__apf" / "report.json").read_text())
    assert report["status"] == "complete" and report["configuration"]["particles"] == 60
    summary = json.loads((out / "batch.json").read_text())
    assert (summary["complete"], summary["failed"], summary["skipped"]) == (1, 0, 0)
    row = summary["trials"][0]
    assert row["sequence"] == str(small_sequence) and row["config"] == "apf"
    assert row["error"] is None and 0 < row["mean_error_mm"] < 200
    assert row["seconds_per_frame"] > 0 and row["seconds_per_frame_median"] > 0
    table = (out / "batch.md").read_text()
    assert "1 trial: 1 complete, 0 failed, 0 skipped." in table
    assert f"| {small_sequence} | apf | complete | {row['mean_error_mm']:.1f} |" in table
    assert "walk__apf: complete" in capsys.readouterr().out


def test_two_configs_a_failed_trial_and_a_restart_on_a_running_scheduler(
        small_sequence, single, scheduler, tmp_path, capsys):
    (tmp_path / "apf.toml").write_text(CONFIGS["apf"])
    (tmp_path / "pf.toml").write_text('prior = "no_such_prior.npz"\n' + CONFIGS["pf"])
    out = tmp_path / "batch"
    args = ["batch", str(small_sequence), "--out", str(out), "--scheduler", scheduler,
            "--configs", str(tmp_path / "apf.toml"), str(tmp_path / "pf.toml"), *RUN]
    with pytest.raises(SystemExit) as exit_:
        main([*args[:2], str(tmp_path / "missing"), *args[2:]])
    assert exit_.value.code == 1
    assert "3 of 4 trials failed" in capsys.readouterr().err
    assert trials(out) == [("walk__apf", "complete"), ("walk__pf", "failed"),
                           ("missing__apf", "failed"), ("missing__pf", "failed")]
    rows = json.loads((out / "batch.json").read_text())["trials"]
    assert "no_such_prior.npz" in rows[1]["error"]
    assert "no such directory" in rows[2]["error"] and "\n" not in rows[2]["error"]
    assert np.array_equal(joints(out / "walk__apf"), single["apf"])
    assert sorted(p.name for p in out.iterdir()) == ["batch.json", "batch.md", "walk__apf"]

    # the configuration mended, the batch again: the complete trial is skipped, not rerun
    (tmp_path / "pf.toml").write_text(CONFIGS["pf"])
    written = (out / "walk__apf" / "joints.npz").stat().st_mtime_ns
    assert main(args) == 0
    assert trials(out) == [("walk__apf", "skipped"), ("walk__pf", "complete")]
    assert (out / "walk__apf" / "joints.npz").stat().st_mtime_ns == written
    for name in CONFIGS:  # two configurations, two folders, the joints of single runs
        assert np.array_equal(joints(out / f"walk__{name}"), single[name])
    assert "walk__apf: skipped" in capsys.readouterr().out

    # a batch of one configuration into the same folder keeps the other complete trial's row
    assert main([*args[:-len(RUN) - 1], *RUN]) == 0
    assert trials(out) == [("walk__pf", "earlier"), ("walk__apf", "skipped")]
    assert "2 trials: 0 complete, 0 failed, 1 skipped, 1 earlier." in (out / "batch.md").read_text()
    assert main([*args[:-len(RUN) - 1], *RUN]) == 0  # and again: still kept
    assert trials(out) == [("walk__pf", "earlier"), ("walk__apf", "skipped")]

    # a complete run of another configuration or frame range is not taken for the trial's result
    (tmp_path / "apf.toml").write_text(CONFIGS["apf"].replace("particles = 60", "particles = 70"))
    with pytest.raises(SystemExit):
        main(args)
    rows = json.loads((out / "batch.json").read_text())["trials"]
    assert [(r["folder"], r["status"]) for r in rows] == [("walk__apf", "failed"),
                                                         ("walk__pf", "skipped")]
    assert "holds a complete run of another configuration" in rows[0]["error"]
    (tmp_path / "apf.toml").write_text(CONFIGS["apf"])
    with pytest.raises(SystemExit):
        main([*args[:-len(RUN)], "--frames", "2:6", *RUN[2:]])
    rows = json.loads((out / "batch.json").read_text())["trials"]
    assert [r["status"] for r in rows] == ["failed", "failed"]
    assert all("another frame range" in r["error"] for r in rows)
    assert (out / "walk__apf" / "joints.npz").stat().st_mtime_ns == written


def test_trials_that_would_share_a_folder_are_refused(tmp_path):
    config = TrackConfig()
    with pytest.raises(BatchError, match="would both write walk__a"):
        plan_trials([tmp_path / "x" / "walk", tmp_path / "y" / "walk"], [("a", config)])
    assert [t.name for t in plan_trials(["a/walk"], [("b", config), ("c", config)])] == [
        "walk__b", "walk__c"]


@pytest.mark.parametrize("extra, message", [
    (["--configs", "{bad}"], "unknown configuration"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "not allowed with"),
])
def test_bad_batch_input_stops_before_any_trial(extra, message, small_sequence, tmp_path,
                                                 capsys):
    (tmp_path / "bad.toml").write_text("partcles = 10\n")
    code = main(["batch", str(small_sequence), "--out", str(tmp_path / "out"),
                 *[a.format(bad=tmp_path / "bad.toml") for a in extra]])
    assert code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_missing_sequence_stops_a_local_batch_before_any_trial(small_sequence, tmp_path,
                                                                  capsys):
    code = main(["batch", str(small_sequence), str(tmp_path / "nope"), "--out",
                 str(tmp_path / "out"), "--workers", "1"])
    err = capsys.readouterr().err
    assert code == 2 and "nope: not a sequence folder" in err and "nothing was run" in err
    assert not (tmp_path / "out").exists()


def test_an_unreachable_scheduler_is_one_line_and_writes_nothing(small_sequence, tmp_path,
                                                                 capsys):
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        code = main(["batch", str(small_sequence), "--out", str(tmp_path / "out"),
                     "--scheduler", "tcp://127.0.0.1:1"])
    err = capsys.readouterr().err
    assert code == 2 and "--scheduler tcp://127.0.0.1:1:" in err and "\n" not in err.strip()
    assert not (tmp_path / "out").exists()
    with pytest.raises(BatchError) as refused:  # unnamed configurations: no "(None)"
        plan_trials([tmp_path / "x" / "walk", tmp_path / "y" / "walk"], [(None, TrackConfig())])
    assert "None" not in str(refused.value) and "would both write walk:" in str(refused.value)


@pytest.fixture
def out_of_step(small_sequence, tmp_path):
    """A copy of the small sequence with its own offsets file (cameras 2 and 3 read shifted)."""
    import shutil

    seq = shutil.copytree(small_sequence, tmp_path / "walk")
    (seq / "offsets.toml").write_text("[offsets]\nC1 = 0.0\nC2 = 1.5\nC3 = -0.75\n")
    return seq


def test_each_sequence_is_tracked_with_its_own_offsets_file(out_of_step, single, scheduler,
                                                            tmp_path):
    (tmp_path / "apf.toml").write_text(CONFIGS["apf"])
    config = ["--config", str(tmp_path / "apf.toml"), *RUN]
    assert main(["track", str(out_of_step), "--out", str(tmp_path / "track"), "--offsets",
                 str(out_of_step / "offsets.toml"), *config]) == 0
    out = tmp_path / "batch"
    args = ["batch", str(out_of_step), "--out", str(out), "--scheduler", scheduler,
            "--offsets", "offsets.toml", "--configs", *config[1:]]
    assert main(args) == 0
    assert trials(out) == [("walk__apf", "complete")]
    tracked = joints(out / "walk__apf")
    assert np.array_equal(tracked, joints(tmp_path / "track"))  # as `track --offsets` does
    assert not np.array_equal(tracked, single["apf"])  # and not as without the offsets
    report = json.loads((out / "walk__apf" / "report.json").read_text())
    assert report["time_offsets"]["offsets"] == {"C1": 0.0, "C2": 1.5, "C3": -0.75}

    # other offsets: the complete run is not taken for the trial's result
    (out_of_step / "offsets.toml").write_text("[offsets]\nC1 = 0.0\nC2 = 1.0\nC3 = -0.75\n")
    with pytest.raises(SystemExit):
        main(args)
    row = json.loads((out / "batch.json").read_text())["trials"][0]
    assert row["status"] == "failed" and "another time offsets" in row["error"]


@pytest.mark.parametrize("name, content, message", [
    ("offsets.toml", None, "no offsets file in the sequence folder"),
    ("offsets.toml", "[offsets]\nC1 = 'late'\n", "must be numbers of frames"),
    ("sub/offsets.toml", "", "not a path"),
])
def test_a_missing_or_bad_offsets_file_stops_the_batch_before_any_trial(
        name, content, message, out_of_step, tmp_path, capsys):
    if content is None:
        (out_of_step / "offsets.toml").unlink()
    elif content:
        (out_of_step / "offsets.toml").write_text(content)
    code = main(["batch", str(out_of_step), "--out", str(tmp_path / "out"), "--offsets", name])
    err = capsys.readouterr().err.strip()
    assert code == 2 and message in err and "\n" not in err
    assert not (tmp_path / "out").exists()


def test_cameras_of_unequal_frame_counts_fail_their_trial_in_one_line(out_of_step, scheduler,
                                                                       tmp_path):
    (out_of_step / "images" / "C3" / "000023.png").unlink()  # C3 stopped a frame early
    out = tmp_path / "batch"
    with pytest.raises(SystemExit):
        main(["batch", str(out_of_step), "--out", str(out), "--scheduler", scheduler,
              "--offsets", "offsets.toml", *RUN])
    row = json.loads((out / "batch.json").read_text())["trials"][0]
    assert row["status"] == "failed" and "\n" not in row["error"]
    assert "frame counts differ between cameras: C1 24, C2 24, C3 23" in row["error"]
    assert "cut them to the same count" in row["error"]
