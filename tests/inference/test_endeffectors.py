"""End-effector tracking (section 3.2): limb state, dynamics, visibility, energies, eq. (5)."""

import cv2
import numpy as np
import pytest

from eetrack.geometry.body import JOINT_NAMES, BodyShape, forward_kinematics
from eetrack.geometry.cameras import Camera
from eetrack.geometry.limbs import (
    LIMB_JOINTS,
    LIMB_NAMES,
    LIMB_PART_INDEX,
    direction_from_tilt,
    limb_joints,
    limb_projection,
    limb_states_from_joints,
    limb_template,
    limb_visibility,
    tilt_from_direction,
)
from eetrack.geometry.projection import contour_points, default_template, project_parts
from eetrack.inference.endeffector_config import EndEffectorConfig
from eetrack.inference.endeffectors import (
    EndEffectorTracker,
    LimbEstimate,
    trust_region,
)
from eetrack.inference.limb_constraint import kinematic_log_likelihood, limb_weights
from eetrack.io.sequence import SequenceFolder, body_shape_for
from eetrack.motion.limb_dynamics import (
    default_limb_dynamics,
    fit_limb_dynamics,
    limb_covariances,
)
from eetrack.observation.image.chamfer import chamfer_errors
from eetrack.observation.image.features import FeatureExtractor, FrameFeatures, distance_map
from eetrack.observation.keypoints.keypoint_term import KeypointConfig, KeypointObservation
from eetrack.observation.limbs.limb_energy import limb_edge_points, limb_energy
from eetrack.training.appearance import train_appearance
from tests.poses import random_poses

J = {name: i for i, name in enumerate(JOINT_NAMES)}


def test_dynamics_defaults_floors_and_bad_input():
    sigma_p, sigma_dir = limb_covariances(None, 60.0)
    default = default_limb_dynamics()
    np.testing.assert_allclose(sigma_p, default["sigma_p"])
    np.testing.assert_allclose(limb_covariances({}, 60.0)[1], sigma_dir)  # a prior without them
    assert sigma_dir.shape == (4, 2, 2)
    frozen = {"fps": np.array(60.0), "sigma_p": np.zeros((4, 3, 3)),
              "sigma_dir": np.zeros((4, 2, 2))}  # 0-d fps as read back from a prior file
    sigma_p, sigma_dir = limb_covariances(frozen, 30.0)
    np.testing.assert_allclose(np.sqrt(np.diagonal(sigma_p, axis1=1, axis2=2)), 0.03 / 30)
    with pytest.raises(ValueError, match="keys"):
        limb_covariances({"fps": 60.0}, 60.0)
    with pytest.raises(ValueError, match=r"shape \(4, 3, 3\)"):
        limb_covariances({**default, "sigma_p": np.zeros((3, 3))}, 60.0)
    with pytest.raises(ValueError, match="clip 0"):
        fit_limb_dynamics([np.zeros((5, 14, 3))], 60.0)


# ----------------------------------------------------------------------------------- energies
def _model_edge_features(joints, shape, cameras):
    """Edges of the cone model itself (visible outline polylines) and their distance maps."""
    template = default_template(3.0)
    xy, visible = contour_points(project_parts(joints[None], shape.radii_array(), cameras),
                                 template)
    edges = []
    for c, cam in enumerate(cameras):
        img = np.zeros((cam.height, cam.width), np.uint8)
        follows = template.follows
        for k in range(template.n_points):
            if visible[0, c, k]:
                here = tuple(np.round(xy[0, c, k]).astype(int))
                if follows[k] and visible[0, c, k - 1]:
                    cv2.line(img, tuple(np.round(xy[0, c, k - 1]).astype(int)), here, 1)
                img[here[1], here[0]] = 1
        edges.append(img > 0)
    edges = np.stack(edges)
    distance = np.stack([distance_map(e, 25.0) for e in edges])
    return FrameFeatures(edges, distance, edges, None)


def test_edge_energy_is_minimal_at_the_true_limb_state():
    rng = np.random.default_rng(4)
    shape = BodyShape()
    pose = np.zeros(36)
    pose[2], pose[5] = 1.0, 0.4
    pose[[16, 19, 26, 32]] = np.deg2rad([30, -20, 40, 50])  # shoulders, hips, knees bent
    joints = forward_kinematics(pose, shape)
    cameras = [Camera.look_at(f"C{k}", (320, 240), 380.0,
                              (4.5 * np.cos(a), 4.5 * np.sin(a), 1.4), (0, 0, 0.9))
               for k, a in enumerate([0.3, 2.2, 4.0])]
    features = _model_edge_features(joints, shape, cameras)
    edges = limb_edge_points(features.edges, joints, shape, cameras, 12.0, 40)
    visibility = limb_visibility(joints, shape, cameras)
    truth = limb_states_from_joints(joints)
    for i, name in enumerate(LIMB_NAMES):
        assert visibility[i].sum() > 1.0, name
        states = np.repeat(truth[i][None], 200, axis=0)
        states[1:, :3] += rng.normal(0, 0.03, (199, 3))
        states[1:, 3:] += rng.normal(0, 0.08, (199, 2))
        proximal = states[:, :3]
        distal = proximal + shape.lengths[name] * direction_from_tilt(states[:, 3:])
        proj = limb_projection(proximal, distal, shape.radii_array()[LIMB_PART_INDEX[i]],
                               cameras)
        d_c = chamfer_errors(proj, limb_template(i, 2.0), features.distance, edges[i], 15.0,
                             10.0)
        energy = limb_energy(d_c, visibility[i])  # eq. (11)
        assert energy[0] < visibility[i].sum(), name  # the model's own edges: < 1 px a view
        assert np.argmin(energy) == 0, name
        offset = np.linalg.norm(states[:, :3] - truth[i, :3], axis=1)
        assert np.median(energy[offset > 0.04]) > 5 * energy[0] + 1.0, name


def test_energy_mixes_appearance_and_edges_by_visibility():
    d_c = np.array([[1.0, 2.0, 3.0], [4.0, 0.0, 0.0]])
    d_a = np.array([[10.0, 0.0, 0.0], [0.0, 0.0, 20.0]])
    v = np.array([1.0, 0.5, 0.0])
    np.testing.assert_allclose(limb_energy(d_c, v), [2.0, 4.0])
    np.testing.assert_allclose(limb_energy(d_c, v, d_a, 0.25), [0.25 * 10 + 0.75 * 2.0,
                                                                 0.75 * 4.0])


# ------------------------------------------------------------------------------------ tracking
@pytest.fixture(scope="module")
def tracked(small_sequence, tmp_path_factory):
    """The four limb filters over frames 0-19 of the shared rendered walk."""
    model, _ = train_appearance([small_sequence], tmp_path_factory.mktemp("app") / "a.npz",
                                frames=range(8))
    with SequenceFolder.open(small_sequence) as seq:
        gt = seq.groundtruth.joints
        shape = body_shape_for(seq, gt[0])
        extractor = FeatureExtractor(seq)
        tracker = EndEffectorTracker(seq.cameras, shape, seq.fps, np.random.default_rng(0),
                                     appearance=model)
        tracker.initialise(gt[0])
        estimates = []
        for t in range(1, 20):  # the pose tracker's prediction: the previous frame's pose
            visibility = limb_visibility(gt[t - 1], shape, seq.cameras)
            estimates.append(tracker.step(extractor(t), extractor.images(t), visibility,
                                          gt[t - 1]))
    return gt[:20], estimates, tracker


def test_limb_filters_recover_the_limb_trajectory(tracked):
    gt, estimates, tracker = tracked
    true_p = gt[1:, LIMB_JOINTS[:, 0]]  # (19, 4, 3)
    true_d = gt[1:, LIMB_JOINTS[:, 1]] - true_p
    true_d /= np.linalg.norm(true_d, axis=-1, keepdims=True)
    p = np.array([e.proximal for e in estimates])
    d = np.array([e.directions for e in estimates])
    error_mm = 1000 * np.linalg.norm(p - true_p, axis=-1)
    angle_deg = np.degrees(np.arccos(np.clip(np.sum(d * true_d, axis=-1), -1, 1)))
    static_mm = 1000 * np.linalg.norm(gt[:1, LIMB_JOINTS[:, 0]] - true_p, axis=-1)
    previous_mm = 1000 * np.linalg.norm(gt[:-1, LIMB_JOINTS[:, 0]] - true_p, axis=-1)
    assert static_mm.mean() > 150.0  # the limbs move far
    # measured: 10.4 mm (8.8-11.6 over generator seeds), 1.4 deg; worst limb 19 mm
    assert error_mm.mean() < 20.0
    assert error_mm.mean(axis=0).max() < 35.0
    assert angle_deg.mean() < 3.0
    # better than holding the previous frame's true limbs (24 mm): the images are used
    assert error_mm.mean() < 0.75 * previous_mm.mean()
    assert all(e.evaluations == 4 * 100 * 3 * 6 for e in estimates)
    assert tracker.swap_counts == {"forearm": 0, "shin": 0}
    last = estimates[-1]
    assert last.position_cov.shape == (4, 3, 3) and np.all(last.direction_std_rad < 0.2)
    assert np.all(last.ess > 1.0)


def _first_frame(sequence):
    """Ground-truth joints of frame 0 (15, 3), the body measured on them and the cameras."""
    with SequenceFolder.open(sequence) as seq:
        gt = seq.groundtruth.joints[0]
        return gt, body_shape_for(seq, gt), seq.cameras


def _blank_features(cameras):
    C, (w, h) = len(cameras), cameras[0].size
    edges = np.zeros((C, h, w), bool)
    return FrameFeatures(edges, np.full((C, h, w), 25.0, np.float32), edges, None)


def test_crossed_shins_are_swapped_back_against_the_prediction(small_sequence):
    gt, shape, cameras = _first_frame(small_sequence)
    crossed = gt.copy()  # the shin filters start on the wrong legs
    crossed[[J["l_knee"], J["l_ankle"], J["r_knee"], J["r_ankle"]]] = gt[
        [J["r_knee"], J["r_ankle"], J["l_knee"], J["l_ankle"]]]
    # no reseeding from the prediction and no trust region around it: the swap test alone must
    # put the shins back
    config = EndEffectorConfig.flat(particles=20, layers=1, reseed_fraction=0.0,
                               trust_radius_m=10.0, trust_angle_rad=np.pi)
    tracker = EndEffectorTracker(cameras, shape, 60.0, np.random.default_rng(1), config)
    tracker.initialise(crossed)
    blind = np.zeros((4, len(cameras)))  # no image evidence: the dynamics alone
    est = tracker.step(_blank_features(cameras), [], blind, gt)
    assert est.swapped == ("shin",)
    assert tracker.swap_counts == {"forearm": 0, "shin": 1}
    np.testing.assert_allclose(est.proximal[2], gt[J["l_knee"]], atol=0.05)
    np.testing.assert_allclose(est.proximal[3], gt[J["r_knee"]], atol=0.05)
    assert est.evaluations == 4 * 20 * len(cameras)
    # nothing more to swap in the next frame
    assert tracker.step(_blank_features(cameras), [], blind, gt).swapped == ()


def test_tracker_rejects_bad_use(small_sequence):
    with SequenceFolder.open(small_sequence) as seq:
        gt, cameras = seq.groundtruth.joints[0], seq.cameras
    tracker = EndEffectorTracker(cameras, BodyShape.from_joints(gt), 60.0,
                                 np.random.default_rng(0))
    features = _blank_features(cameras)
    with pytest.raises(RuntimeError, match="before initialise"):
        tracker.step(features, [], np.zeros((4, 3)), gt)
    tracker.initialise(gt)
    with pytest.raises(ValueError, match=r"visibility must be finite with shape \(4, 3\)"):
        tracker.step(features, [], np.zeros((4, 2)), gt)
    with pytest.raises(ValueError, match="alpha_a"):
        EndEffectorConfig.flat(alpha_a=1.5)
    with pytest.raises(ValueError, match="layers"):
        EndEffectorConfig.flat(layers=0)


# ---------------------------------------------------------------------------------- eq. (5)
def _estimate_of(joints, shape):
    states = limb_states_from_joints(joints)
    proximal, distal = limb_joints(states, shape)
    return LimbEstimate(states, proximal, distal, np.zeros((4, 3, 3)), np.zeros(4),
                        np.ones((4, 3)), np.full(4, 100.0), 0)


def test_kinematic_log_likelihood_is_maximal_at_the_estimate_and_matches_eq_5():
    rng = np.random.default_rng(5)
    shape = BodyShape()
    joints = forward_kinematics(random_poses(rng, 1), shape)
    estimate = _estimate_of(joints[0], shape)
    sp, sd = 0.03, 0.1
    const = -2.5 * np.log(2 * np.pi) - 3 * np.log(sp) - 2 * np.log(sd)
    # a pose whose left forearm is shifted by 2 cm and whose right shin is turned by 0.15 rad
    moved = joints.copy()
    moved[0, [J["l_elbow"], J["l_wrist"]]] += [0.0, 0.02, 0.0]
    knee, ankle = moved[0, J["r_knee"]], moved[0, J["r_ankle"]]
    axis = (ankle - knee) / np.linalg.norm(ankle - knee)
    normal = np.cross(axis, [1.0, 0.0, 0.0])
    normal /= np.linalg.norm(normal)
    moved[0, J["r_ankle"]] = knee + np.linalg.norm(ankle - knee) * (
        np.cos(0.15) * axis + np.sin(0.15) * normal)
    ll = kinematic_log_likelihood(np.concatenate([joints, moved]), estimate, sp, sd)
    assert ll.shape == (2,)
    assert ll[0] == pytest.approx(4 * const)
    per_limb = np.array([-0.5 * 0.02**2 / sp**2, 0.0, 0.0, -0.5 * 0.15**2 / sd**2]) + const
    assert ll[1] == pytest.approx(per_limb.sum())
    w = np.array([1.0, 0.0, 0.5, 0.25])
    weighted = kinematic_log_likelihood(moved, estimate, sp, sd, w)
    assert weighted[0] == pytest.approx(per_limb @ w)
    # every random perturbation of the pose scores lower than f(x) = g
    others = joints + rng.normal(0, 0.02, (50, 15, 3))
    assert np.all(kinematic_log_likelihood(others, estimate, sp, sd) < ll[0])
    np.testing.assert_allclose(limb_weights(np.array([[1, 1, 1], [0.5, 0, 0], [0, 0, 0],
                                                      [0.6, 0.6, 0]])), [1, 0.25, 0, 0.6])


def test_reseeding_gives_a_lost_limb_filter_the_way_back(small_sequence):
    gt, shape, cameras = _first_frame(small_sequence)
    lost = gt.copy()
    lost[[J["l_elbow"], J["l_wrist"]]] += np.array([0.0, 0.0, 0.5])  # half a metre off
    # no trust region: it alone would pull the lost particles back (tested on its own)
    config = EndEffectorConfig.flat(particles=40, layers=1, reseed_fraction=0.25,
                               trust_radius_m=10.0, trust_angle_rad=np.pi)
    tracker = EndEffectorTracker(cameras, shape, 60.0, np.random.default_rng(2), config)
    tracker.initialise(lost)
    tracker.step(_blank_features(cameras), [], np.zeros((4, len(cameras))), gt)
    elbows = tracker.particles[0, :, :3]
    near = np.linalg.norm(elbows - gt[J["l_elbow"]], axis=1) < 0.1
    # about a quarter of the particles restarted at the predicted elbow (then one diffusion)
    assert 0.15 <= near.mean() <= 0.4
    far = np.linalg.norm(elbows - lost[J["l_elbow"]], axis=1) < 0.1
    assert far.mean() > 0.5


def test_keypoints_hold_a_limb_filter_that_the_edges_cannot(small_sequence):
    """With no image edges, only the elbow and wrist detections can bring the forearm back."""
    gt, shape, cameras = _first_frame(small_sequence)
    off = gt.copy()
    off[[J["l_elbow"], J["l_wrist"]]] += np.array([0.0, 0.08, 0.06])  # 10 cm off
    xy = np.stack([cam.project(gt) for cam in cameras])  # perfect detections of every joint
    seen = KeypointObservation(cameras, xy, np.full((len(cameras), 15), 0.9), KeypointConfig())
    errors = {}
    for use in (True, False):
        config = EndEffectorConfig.flat(particles=60, layers=4, reseed_fraction=0.0, keypoints=use)
        # 15 fps: the dynamics can move the elbow by centimetres a frame
        tracker = EndEffectorTracker(cameras, shape, 15.0, np.random.default_rng(3), config)
        tracker.initialise(off)
        for _ in range(6):  # the prediction stays at the wrong arm: no way back but the keypoints
            est = tracker.step(_blank_features(cameras), [], np.zeros((4, len(cameras))), off,
                               seen)
        errors[use] = (np.linalg.norm(est.proximal[0] - gt[J["l_elbow"]]),
                       np.linalg.norm(est.distal[0] - gt[J["l_wrist"]]))
    assert max(errors[True]) < 0.04, errors
    assert min(errors[False]) > 0.06, errors


def test_kinematic_gate_truncates_the_penalty_of_far_poses():
    rng = np.random.default_rng(8)
    shape = BodyShape()
    joints = forward_kinematics(random_poses(rng, 1), shape)
    estimate = _estimate_of(joints[0], shape)
    far = joints + np.array([0.3, 0.0, 0.0])  # every limb 10 sigma_p away
    farther = joints + np.array([0.6, 0.0, 0.0])
    near = joints + np.array([0.03, 0.0, 0.0])  # 1 sigma_p
    plain = kinematic_log_likelihood(np.concatenate([near, far, farther]), estimate, 0.03, 0.1)
    gated = kinematic_log_likelihood(np.concatenate([near, far, farther]), estimate, 0.03, 0.1,
                                     gate=4.0)
    assert plain[1] > plain[2]  # the Gaussian keeps pushing
    assert gated[1] == pytest.approx(gated[2])  # the gated constraint does not
    assert gated[0] == pytest.approx(plain[0])  # and is the Gaussian near g
    assert gated[0] - gated[1] == pytest.approx(4 * 0.5 * (16 - 1))


def test_trust_region_bounds_position_and_direction_and_leaves_the_inside_alone():
    rng = np.random.default_rng(9)
    predicted = np.concatenate([[0.2, -0.1, 0.5], tilt_from_direction(np.array([0.0, 0.6, -0.8]))])
    states = np.repeat(predicted[None], 400, axis=0)
    states[:, :3] += rng.normal(0, 0.2, (400, 3))
    states[:, 3:] += rng.normal(0, 1.0, (400, 2))
    out = trust_region(states, predicted, 0.15, 0.5)
    distance = np.linalg.norm(out[:, :3] - predicted[:3], axis=1)
    d, d0 = direction_from_tilt(out[:, 3:]), direction_from_tilt(predicted[3:])
    angle = np.arccos(np.clip(d @ d0, -1, 1))
    before = np.linalg.norm(states[:, :3] - predicted[:3], axis=1)
    angle_before = np.arccos(np.clip(direction_from_tilt(states[:, 3:]) @ d0, -1, 1))
    assert np.all(distance <= 0.15 + 1e-9) and np.all(angle <= 0.5 + 1e-9)
    outside = before > 0.15
    assert outside.any() and np.allclose(distance[outside], 0.15)
    # positions keep their direction from the prediction, directions their plane
    u0 = (states[outside, :3] - predicted[:3]) / before[outside, None]
    u1 = (out[outside, :3] - predicted[:3]) / 0.15
    np.testing.assert_allclose(u0, u1, atol=1e-9)
    turned = angle_before > 0.5
    assert turned.any() and np.allclose(angle[turned], 0.5)
    d_before = direction_from_tilt(states[turned, 3:])
    normal = np.cross(d0, d_before)
    np.testing.assert_allclose(np.sum(normal * d[turned], axis=1), 0.0, atol=1e-9)
    inside = ~outside & ~turned
    np.testing.assert_allclose(out[inside], states[inside])
