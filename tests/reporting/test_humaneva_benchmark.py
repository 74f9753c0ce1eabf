"""The HumanEva-I benchmark protocol, on a fixture tree written with the builders of test_humaneva.

The tree holds S1 Walking trial 1 (videos, sync, calibration, mocap) as in test_humaneva, plus a
mocap-only Walking trial 3 with other motion (a later stretch of the same walk) to train the
prior on, and a Jog trial 1 whose markers are incomplete (it must be reported, not used).
"""

import json
import shutil

import numpy as np
import pytest

from eetrack.datasets.humaneva.joints import (
    endpoints_from_joints,
    joints_from_endpoints,
    official_error_mm,
    official_terms_mm,
)
from eetrack.datasets.humaneva.layout import HumanEvaError
from eetrack.datasets.humaneva.trial import HumanEvaTrial
from eetrack.geometry.body import JOINT_NAMES
from eetrack.inference.tracker import TrackConfig
from eetrack.motion.prior import load_prior
from eetrack.reporting.evaluation import joint_errors_mm
from eetrack.reporting.humaneva_benchmark import TERM_POINTS, prior_training_clips, run_benchmark
from tests.datasets.test_humaneva import (
    R_M,
    known_joints,
    markers_from_joints,
    write_mat,
    write_walking_trial,
)

FRAMES = "6:13"  # 8 synced frames; frame 11 (GT frame 9 of test_humaneva) is made invalid
OTHER_ROWS = 160  # mocap rows of the training trial (120 Hz)
INVALID_GT_FRAME = 9


def _available_methods():
    methods = ["pf", "apf"]
    try:
        TrackConfig(method="ee")
    except ValueError:
        return methods
    return [*methods, "ee"]


def build_tree(root, other_mocap=True):
    """A HumanEva-I tree: S1 Walking 1 as test_humaneva's, plus Walking 3 and a bad Jog 1."""
    base = write_walking_trial(root, {INVALID_GT_FRAME: "LTOE"})
    if other_mocap:
        labels, markers = markers_from_joints(known_joints(2.0 + np.arange(OTHER_ROWS) / 120.0))
        markers[70, labels.index("RHEE")] = 0.0  # an invalid row: the clip is cut there
        write_mat(base / "Mocap_Data" / "Walking_3.mat", labels, markers)
        renamed = [lab.replace("RHUO", "RHUX") for lab in labels]
        write_mat(base / "Mocap_Data" / "Jog_1.mat", renamed, markers[:20])
    return root


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    return build_tree(tmp_path_factory.mktemp("humaneva"))


@pytest.fixture(scope="module")
def benchmark(tree, tmp_path_factory):
    out = tmp_path_factory.mktemp("benchmark")
    report = run_benchmark(tree, "S1", "Walking", 1, ("C1", "C2", "C3"), frames=FRAMES, out=out,
                           particles_budget=1200, seed=3)
    return out, report


def test_prior_is_trained_on_the_other_mocap(tree, benchmark):
    out, report = benchmark
    clips, sources = prior_training_clips(HumanEvaTrial.open(tree, "S1", "Walking", 1, ()))
    # rows 0..69 and 71..159 at 120 Hz -> 35 and 45 frames at 60 Hz
    assert [len(c) for c in clips] == [35, 45]
    by_file = {s["file"].rsplit("/", 1)[-1]: s for s in sources}
    assert set(by_file) == {"Walking_3.mat", "Jog_1.mat"}  # never Walking_1.mat or Static.mat
    assert "no point labelled" in by_file["Jog_1.mat"]["error"]
    assert by_file["Walking_3.mat"]["valid_rows"] == OTHER_ROWS - 1
    truth = known_joints(2.0 + np.arange(70)[::2] / 120.0) / 1000
    np.testing.assert_allclose(clips[0], truth, atol=1e-6)
    prior = load_prior(out / "prior.npz")
    assert report["prior"]["path"] == str(out / "prior.npz")
    assert report["prior"]["training_frames"] == 80 and prior.K == 6 and prior.fps == 60.0
    assert [s.rsplit("/", 1)[-1] for s in prior.sources] == ["Walking_3.mat"]
    assert set(prior.limb_dynamics) >= {"sigma_p", "sigma_dir"}


def test_report_lists_every_method_with_official_errors(tree, benchmark):
    out, report = benchmark
    methods = report["methods"]
    assert list(methods) == _available_methods()
    assert report["frames"] == [6, 13] and report["initial_frame"] == 6
    # synced frame k is GT frame k - 1 - min(DELAYS) = k - 2: frame 11 is invalid
    assert report["tracked_frames"] == list(range(7, 14))
    assert report["evaluated_frames"] == 6
    with np.load(out / "sequence" / "humaneva.npz") as extra:
        synced, truth = extra["frames"], extra["endpoints"]
    np.testing.assert_array_equal(synced, np.arange(6, 14))
    valid = synced[1:] != 11
    for name, m in methods.items():
        assert np.isfinite([m["official_error_mm"], m["official_relative_error_mm"],
                            *m["per_joint_error_mm"].values()]).all()
        with np.load(out / name / "joints.npz") as saved:
            np.testing.assert_array_equal(saved["frames"], np.arange(8))
            estimate = endpoints_from_joints(saved["joints"][1:][valid], R_M)
        assert m["official_error_mm"] == pytest.approx(
            official_error_mm(estimate, truth[1:][valid]).mean(), rel=1e-12)
        assert m["official_relative_error_mm"] == pytest.approx(
            official_error_mm(estimate, truth[1:][valid], relative=True).mean(), rel=1e-12)
        assert m["per_frame_error_mm"][11 - 7] is None
        assert np.mean([v for v in m["per_frame_error_mm"] if v is not None]) == pytest.approx(
            m["official_error_mm"])
        # the official error is the mean of the 15 per-joint terms
        assert np.mean(list(m["per_joint_error_mm"].values())) == pytest.approx(
            m["official_error_mm"])
        terms = official_terms_mm(estimate, truth[1:][valid]).mean(axis=0)
        np.testing.assert_allclose(list(m["per_joint_error_mm"].values()), terms, rtol=1e-12)
        assert m["seconds_per_frame"] > 0
    assert json.loads((out / "benchmark.json").read_text())["methods"].keys() == methods.keys()


def test_thorax_term_follows_the_thorax_joint(benchmark):
    out, report = benchmark
    with np.load(out / "sequence" / "humaneva.npz") as extra:
        synced, truth = extra["frames"], extra["endpoints"]
    valid = synced[1:] != 11
    truth_joints = joints_from_endpoints(truth[1:][valid])
    for name, m in report["methods"].items():
        with np.load(out / name / "joints.npz") as saved:
            joints = saved["joints"][1:][valid]
        np.testing.assert_allclose(list(m["joint_error_mm"].values()),
                                   joint_errors_mm(joints, truth_joints).mean(axis=0))
        # the same tracked joints, scored both ways: the estimate's torsoProximal and TRXO are
        # placed as the official construction places them, so the thorax term follows the joint
        assert abs(m["per_joint_error_mm"]["thorax"] - m["joint_error_mm"]["thorax"]) < 10, name
        for joint in set(JOINT_NAMES) - {"thorax"}:  # the fixture's other terms: the joint itself
            assert m["per_joint_error_mm"][joint] == pytest.approx(m["joint_error_mm"][joint],
                                                                   abs=1e-6), (name, joint)
    exact = report["exact_joints"]
    assert max(exact["per_joint_error_mm"].values()) < 1 and exact["official_error_mm"] < 1
    assert max(exact["joint_error_mm"].values()) < 1e-9
    assert report["term_points"] == TERM_POINTS


def test_budgets_are_equal(benchmark):
    _, report = benchmark
    methods = report["methods"]
    assert {m["likelihood_budget"] for m in methods.values()} == {1200}
    assert (methods["pf"]["particles"], methods["apf"]["particles"]) == (1200, 120)
    # the image likelihood is evaluated once per particle, layer and camera, pose and limbs
    for method in methods.values():
        assert method["likelihood_evaluations_per_frame"] == 1200 * 3
    # ee keeps its limb filters' default share (30 %): 4 x 15 particles x 6 layers
    assert methods["ee"]["particles"] == (1200 - 4 * 15 * 6) // 10


def test_markdown_and_figures(benchmark):
    out, report = benchmark
    text = (out / "benchmark.md").read_text(encoding="utf-8")
    for name in report["methods"]:
        assert f"| {name} |" in text
        assert (out / name / "report.json").is_file()
    assert "| l_knee |" in text and "PCA prior, K = 6" in text
    thorax = report["methods"]["pf"]
    assert (f"| thorax | {TERM_POINTS['thorax']} | "
            f"{report['exact_joints']['per_joint_error_mm']['thorax']:.1f} | "
            f"{thorax['per_joint_error_mm']['thorax']:.1f} / "
            f"{thorax['joint_error_mm']['thorax']:.1f} |") in text
    for figure in ("per_joint_error.png", "error_over_time.png"):
        assert (out / figure).stat().st_size > 0
    if "ee" not in report["methods"]:
        assert any("'ee' skipped" in n for n in report["notes"])


def test_conversion_is_reused_and_checked(tree, benchmark, tmp_path):
    out = tmp_path / "again"
    shutil.copytree(benchmark[0] / "sequence", out / "sequence")
    stamp = (out / "sequence" / "groundtruth.npz").stat().st_mtime_ns
    report = run_benchmark(tree, frames=FRAMES, out=out, methods=("pf",), particles_budget=20)
    assert (out / "sequence" / "groundtruth.npz").stat().st_mtime_ns == stamp
    assert list(report["methods"]) == ["pf"]
    with pytest.raises(HumanEvaError, match=r"synced frames 6-13, not .* synced frames 6-12"):
        run_benchmark(tree, frames="6:12", out=out, methods=("pf",), particles_budget=20)


def test_without_other_mocap_falls_back_to_the_random_walk(tmp_path):
    root = build_tree(tmp_path / "tree", other_mocap=False)
    report = run_benchmark(root, frames="6:8", out=tmp_path / "out", methods=("pf",),
                           particles_budget=20)
    assert report["prior"]["path"] == "none" and report["prior"]["kind"] == "random walk"
    assert any("no other mocap of S1" in n for n in report["notes"])
    assert "random walk" in (tmp_path / "out" / "benchmark.md").read_text(encoding="utf-8")
    assert not (tmp_path / "out" / "prior.npz").exists()


def test_errors(tree, tmp_path):
    with pytest.raises(ValueError, match="methods must be among"):
        run_benchmark(tree, frames=FRAMES, out=tmp_path / "a", methods=("pf", "icp"))
    with pytest.raises(ValueError, match="fewer than 2 particles per layer"):
        run_benchmark(tree, frames=FRAMES, out=tmp_path / "b", methods=("apf",),
                      particles_budget=10)
    with pytest.raises(HumanEvaError, match=r"Jog_1_\(C1\)\.ofs: missing sync file"):
        run_benchmark(tree, action="Jog", out=tmp_path / "c")
    with pytest.raises(HumanEvaError, match="the files end at synced frame"):
        run_benchmark(tree, frames="6:99", out=tmp_path / "d")


def test_command_line_benchmark(tree, tmp_path, capsys):
    from eetrack.cli import main

    out = tmp_path / "cli"
    assert main(["humaneva", "benchmark", str(tree), "--frames", FRAMES, "--methods", "pf",
                 "--particles-budget", "20", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    report = json.loads((out / "benchmark.json").read_text())
    assert f"{report['methods']['pf']['official_error_mm']:.1f} mm" in printed
    assert main(["humaneva", "benchmark", str(tree), "--methods", "icp", "--out",
                 str(tmp_path / "bad")]) == 2
