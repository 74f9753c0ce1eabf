"""A procedural walking gait on a circle, as 36-DOF poses of :mod:`eetrack.geometry.body`.

The gait cycle of the right leg has phase ``phi`` in cycles (0 = right heel strike); the left leg
runs half a cycle later. The joint angle curves follow the textbook sagittal patterns:

- hip flexion ``off + A w(phi)``, ``w`` a smoothed wave from +1 at heel strike down to -1 at 50% of
  the cycle (steady extension in stance), back to +1 by 85%; the amplitude ``A`` keeps the stance
  foot still at mid stance (:attr:`GaitParameters.hip_amplitude_rad`);
- knee flexion with two humps: a small one in loading response (about 15 degrees at 14% of the
  cycle) and a large one in swing (about 60 degrees at 72%);
- arms swing opposite to the legs, elbows slightly bent and bending more when the arm is forward;
- the pelvis yaws with the swinging leg and rolls down on the swing side; the thorax
  counter-rotates;
- the root height puts the lower ankle at ``ankle_height = 0.045 stature`` (plus a small lift at
  double support), so the stance foot stays on the floor and the vertical bob follows.

The pelvis walks at constant speed along a circle centred at the world origin (Z up, floor z = 0),
heading tangent to the circle. Slow, small seeded perturbations of every joint angle keep the cycles
from repeating exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from eetrack.geometry.body import (
    DOF_INDEX,
    N_DOF,
    REFERENCE_LENGTHS_M,
    REFERENCE_STATURE_M,
    BodyShape,
    J,
    forward_kinematics,
    root_rotation,
)

__all__ = ["ANKLE_HEIGHT_FRACTION", "STYLES", "GaitParameters", "walking_poses"]

#: Height of the ankle joint above the floor in standing, as a fraction of stature.
ANKLE_HEIGHT_FRACTION = 0.045

#: Gait styles of :meth:`GaitParameters.styled`: (factors on parameters, degrees added to
#: angles). ``stooped``: slow short steps, bent at the hips (mean hip flexion about 30
#: degrees) with the trunk leaning forward and the stance knee bent (a stylised walk);
#: ``brisk``: fast long strides, high swing knees, elbows bent and pumping, on a wider circle
#: (towards a jog; a foot stays on the floor); ``run``: a jog at about 2.5 m/s and 160 steps a
#: minute, swing knees flexed past 100 degrees, elbows at about 90 degrees and the pelvis
#: bouncing by about 7 cm (the lower foot leaves the floor around each heel strike)
STYLES = {
    "walk": ({}, {}),
    "stooped": ({"speed_m_s": 0.6, "stride_length_m": 0.7},
                {"hip_offset_rad": 20.0, "knee_stance_rad": 30.0, "knee_swing_rad": 10.0,
                 "trunk_lean_rad": 22.0, "elbow_flexion_rad": 25.0}),
    "brisk": ({"speed_m_s": 1.7, "stride_length_m": 1.25, "arm_swing_rad": 1.8,
               "heel_lift_m": 2.0, "circle_radius_m": 1.3},
              {"knee_swing_rad": 22.0, "elbow_flexion_rad": 55.0, "trunk_lean_rad": 6.0}),
    "run": ({"speed_m_s": 2.0, "stride_length_m": 1.4, "arm_swing_rad": 2.0,
             "heel_lift_m": 5.0, "circle_radius_m": 1.3},
            {"knee_stance_rad": 20.0, "knee_swing_rad": 45.0, "elbow_flexion_rad": 60.0,
             "trunk_lean_rad": 8.0}),
}

#: Body proportions drawn per subject: factor on the reference length of each segment kind.
_PROPORTION_RANGES = {
    "hip_width": 0.08, "torso": 0.05, "head": 0.03, "clavicle": 0.07, "upperarm": 0.05,
    "forearm": 0.05, "thigh": 0.04, "shin": 0.04,
}


def _kind(length_name: str) -> str:
    return length_name[2:] if length_name[:2] in ("l_", "r_") else length_name


def _bump(phase: np.ndarray, centre: float, width: float) -> np.ndarray:
    """Periodic Gaussian bump of a phase in cycles, 1 at ``centre``."""
    d = (phase - centre + 0.5) % 1.0 - 0.5
    return np.exp(-0.5 * (d / width) ** 2)


def _hip_wave(n_samples: int = 512, smoothing: float = 0.05) -> np.ndarray:
    """One cycle of the hip flexion curve, shape (n_samples,), between -1 and +1.

    Piecewise linear: steady extension over the stance phase (heel strike to 50%), flexion in
    early and mid swing, held in terminal swing; smoothed by a periodic Gaussian of ``smoothing``
    cycles. Close to the measured curve, and the steady extension in stance keeps the stance foot
    from sliding (a pure sinusoid makes it slide).
    """
    phase = np.arange(n_samples) / n_samples
    keys = np.interp(phase, [0.0, 0.5, 0.85, 1.0], [1.0, -1.0, 1.0, 1.0])
    freq = np.fft.rfftfreq(n_samples, d=1.0 / n_samples)
    wave = np.fft.irfft(np.fft.rfft(keys) * np.exp(-0.5 * (2 * np.pi * freq * smoothing) ** 2),
                        n_samples)
    return 2 * (wave - wave.min()) / (wave.max() - wave.min()) - 1


_HIP_WAVE = _hip_wave()
#: steepest slope of the hip wave in stance, per cycle
_HIP_SLOPE = float(-np.min(np.gradient(_HIP_WAVE)) * _HIP_WAVE.size)


@dataclass(frozen=True)
class GaitParameters:
    """Subject and gait of one synthetic walk.

    Angles in radians, lengths in metres. :meth:`random` draws a plausible set from a seed.

    Parameters
    ----------
    speed_m_s : float
        Walking speed of the pelvis along the circle.
    stride_length_m : float
        Distance covered in one gait cycle (two steps).
    stature_m : float
        Standing height, floor to the top of the head.
    proportions : dict of str to float
        Factor on the reference length per segment kind (``hip_width``, ``torso``, ``head``,
        ``clavicle``, ``upperarm``, ``forearm``, ``thigh``, ``shin``), before the lengths are
        rescaled to ``stature_m``.
    hip_offset_rad : float
        Mean hip flexion over the cycle.
    knee_stance_rad, knee_swing_rad : float
        Heights of the stance and swing humps of knee flexion.
    arm_swing_rad : float
        Amplitude of shoulder flexion.
    elbow_flexion_rad : float
        Elbow flexion with the arm hanging; it grows by half of it with the arm forward.
    shoulder_abduction_rad : float
        Constant abduction keeping the arms clear of the torso.
    pelvis_yaw_rad, pelvis_roll_rad : float
        Amplitudes of pelvis rotation about the vertical and the forward axis.
    torso_twist_rad : float
        Amplitude of the thorax counter-rotation in the world.
    trunk_lean_rad : float
        Forward lean of the trunk (waist flexion); the neck compensates.
    heel_lift_m : float
        Rise of the lower ankle around double support (heel strike and push-off).
    circle_radius_m : float
        Radius of the walked circle around the world origin.
    counter_clockwise : bool
        Walking direction seen from above.
    start_angle_rad : float
        Position on the circle at time 0 (azimuth of the pelvis).
    start_phase : float
        Gait phase at time 0, cycles in [0, 1).
    """

    speed_m_s: float = 1.25
    stride_length_m: float = 1.38
    stature_m: float = REFERENCE_STATURE_M
    proportions: dict[str, float] = field(default_factory=lambda: dict.fromkeys(
        _PROPORTION_RANGES, 1.0))
    hip_offset_rad: float = np.deg2rad(5.0)
    knee_stance_rad: float = np.deg2rad(15.0)
    knee_swing_rad: float = np.deg2rad(58.0)
    arm_swing_rad: float = np.deg2rad(18.0)
    elbow_flexion_rad: float = np.deg2rad(18.0)
    shoulder_abduction_rad: float = np.deg2rad(8.0)
    pelvis_yaw_rad: float = np.deg2rad(5.0)
    pelvis_roll_rad: float = np.deg2rad(3.5)
    torso_twist_rad: float = np.deg2rad(4.0)
    trunk_lean_rad: float = np.deg2rad(3.0)
    heel_lift_m: float = 0.015
    circle_radius_m: float = 1.2
    counter_clockwise: bool = True
    start_angle_rad: float = 0.0
    start_phase: float = 0.0

    def __post_init__(self):
        if set(self.proportions) != set(_PROPORTION_RANGES):
            raise ValueError(f"proportions must have the keys {sorted(_PROPORTION_RANGES)}, "
                             f"got {sorted(self.proportions)}")
        for name in ("speed_m_s", "stride_length_m", "stature_m", "circle_radius_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"gait {name} must be positive, got {value}")

    @classmethod
    def random(cls, rng: np.random.Generator) -> GaitParameters:
        """A plausible adult walk: speed 1.0-1.5 m/s, stature 1.55-1.95 m, cadence ~100-120/min.

        Parameters
        ----------
        rng : numpy.random.Generator
        """
        speed = rng.uniform(1.0, 1.5)
        stature = rng.uniform(1.55, 1.95)
        # stride grows with stature and (weakly) with speed; cadence stays in the normal range
        stride = stature * rng.uniform(0.74, 0.84) * np.sqrt(speed / 1.25)
        deg = np.deg2rad
        return cls(
            speed_m_s=float(speed),
            stride_length_m=float(stride),
            stature_m=float(stature),
            proportions={k: float(rng.uniform(1 - r, 1 + r)) for k, r in
                         _PROPORTION_RANGES.items()},
            hip_offset_rad=float(deg(rng.uniform(3.0, 8.0))),
            knee_stance_rad=float(deg(rng.uniform(10.0, 20.0))),
            knee_swing_rad=float(deg(rng.uniform(52.0, 66.0))),
            arm_swing_rad=float(deg(rng.uniform(12.0, 26.0))),
            elbow_flexion_rad=float(deg(rng.uniform(10.0, 28.0))),
            shoulder_abduction_rad=float(deg(rng.uniform(6.0, 11.0))),
            pelvis_yaw_rad=float(deg(rng.uniform(3.0, 7.0))),
            pelvis_roll_rad=float(deg(rng.uniform(2.0, 5.0))),
            torso_twist_rad=float(deg(rng.uniform(2.0, 6.0))),
            trunk_lean_rad=float(deg(rng.uniform(1.0, 6.0))),
            heel_lift_m=float(rng.uniform(0.005, 0.025)),
            circle_radius_m=float(rng.uniform(1.1, 1.3)),
            counter_clockwise=bool(rng.integers(2)),
            start_angle_rad=float(rng.uniform(-np.pi, np.pi)),
            start_phase=float(rng.uniform(0.0, 1.0)),
        )

    def styled(self, style: str) -> GaitParameters:
        """The same subject's gait in a style of :data:`STYLES` (``"walk"``: unchanged).

        Parameters
        ----------
        style : str

        Returns
        -------
        GaitParameters
        """
        if style not in STYLES:
            raise ValueError(f"gait style must be one of {sorted(STYLES)}, got {style!r}")
        factors, degrees = STYLES[style]
        changed = {name: getattr(self, name) * f for name, f in factors.items()}
        changed.update({name: getattr(self, name) + float(np.deg2rad(d))
                        for name, d in degrees.items()})
        return replace(self, **changed)

    @property
    def stride_frequency_hz(self) -> float:
        """Gait cycles per second."""
        return self.speed_m_s / self.stride_length_m

    @property
    def cadence_steps_per_min(self) -> float:
        """Steps (half cycles) per minute."""
        return 120.0 * self.stride_frequency_hz

    @property
    def ankle_height_m(self) -> float:
        """Height of the stance ankle above the floor."""
        return ANKLE_HEIGHT_FRACTION * self.stature_m

    def body_shape(self) -> BodyShape:
        """Segment lengths from the reference lengths, the proportions and the stature.

        Returns
        -------
        BodyShape
            Lengths whose :attr:`BodyShape.stature_m` equals :attr:`stature_m`; cone radii scaled
            by stature (they are not used to render the synthetic subject).
        """
        lengths = {k: v * self.proportions[_kind(k)] for k, v in REFERENCE_LENGTHS_M.items()}
        scale = self.stature_m / BodyShape(lengths=lengths).stature_m
        lengths = {k: v * scale for k, v in lengths.items()}
        radius_scale = self.stature_m / REFERENCE_STATURE_M
        radii = {p: (r0 * radius_scale, r1 * radius_scale) for p, (r0, r1) in
                 BodyShape().radii.items()}
        return BodyShape(lengths=lengths, radii=radii)

    @property
    def hip_amplitude_rad(self) -> float:
        """Hip flexion amplitude that keeps the stance foot still at mid stance.

        The foot moves back relative to the hip at ``L cos(off) A |w'| f`` (``w'`` the slope of
        the hip wave at mid stance, per cycle, ``f`` the stride frequency), which must equal the
        walking speed ``stride f``.
        """
        L = self.body_shape().lengths
        leg_m = 0.97 * 0.5 * (L["l_thigh"] + L["r_thigh"] + L["l_shin"] + L["r_shin"])
        return float(self.stride_length_m / (leg_m * np.cos(self.hip_offset_rad) * _HIP_SLOPE))


def _leg_angles(phase: np.ndarray, params: GaitParameters, shin_fraction: float,
                amplitude_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Hip and knee flexion (radians) of one leg at gait phases (cycles), each of shape (T,).

    ``shin_fraction`` is shin / (thigh + shin): the hip flexes by that fraction of the stance knee
    flexion, which keeps the foot in place while the knee absorbs the loading.
    ``amplitude_scale`` scales the hip amplitude (the outer leg of a turn makes longer steps).
    """
    grid = np.arange(_HIP_WAVE.size + 1) / _HIP_WAVE.size
    wave = np.interp(phase % 1.0, grid, np.append(_HIP_WAVE, _HIP_WAVE[0]))
    stance_knee = params.knee_stance_rad * _bump(phase, 0.14, 0.07)
    hip = (params.hip_offset_rad + amplitude_scale * params.hip_amplitude_rad * wave
           + shin_fraction * stance_knee)
    knee = np.deg2rad(4.0) + stance_knee + params.knee_swing_rad * _bump(phase, 0.72, 0.11)
    return hip, knee


def _arm_angles(phase: np.ndarray, params: GaitParameters) -> tuple[np.ndarray, np.ndarray]:
    """Shoulder and elbow flexion (radians) of the arm on the side of the leg at ``phase``."""
    forward = np.cos(2 * np.pi * (phase - 0.45))  # +1: arm forward, with the opposite leg
    shoulder = np.deg2rad(-3.0) + params.arm_swing_rad * forward
    elbow = params.elbow_flexion_rad * (1.0 + 0.25 * (1.0 + forward))
    return shoulder, elbow


def _smooth_jitter(n_frames: int, fps: float, n_angles: int, rng: np.random.Generator
                   ) -> np.ndarray:
    """Slow random perturbations (about 1 degree), shape (T, n_angles)."""
    t = np.arange(n_frames) / fps
    amp = np.deg2rad(rng.uniform(0.2, 0.8, (3, n_angles)))
    freq_hz = rng.uniform(0.1, 0.6, (3, n_angles))
    phase = rng.uniform(0, 2 * np.pi, (3, n_angles))
    return np.sum(amp * np.sin(2 * np.pi * freq_hz * t[:, None, None] + phase), axis=1)


def _add(poses: np.ndarray, name: str, value) -> None:
    """Add ``value`` (scalar or (T,)) to the angle ``name`` of every pose, (T, 36) in place."""
    poses[:, DOF_INDEX[name]] += value


def _add_limb_swings(poses: np.ndarray, params: GaitParameters, L: dict, sides: tuple,
                     roll: np.ndarray, turn_rad_s: float) -> None:
    """Add the legs' and arms' swings to ``poses`` (T, 36) in place.

    ``sides``: (side, phase (T,), lateral) of each side; ``roll``: (T,) the pelvis roll.
    """
    for side, phase, lateral in sides:
        # the hip on the outside of the circle moves faster, and so must the leg
        hip_y_m = lateral * 0.5 * L["hip_width"]
        hip, knee = _leg_angles(phase, params, L[f"{side}_shin"] / (
            L[f"{side}_thigh"] + L[f"{side}_shin"]), 1.0 - turn_rad_s * hip_y_m / params.speed_m_s)
        _add(poses, f"{side}_hip_flexion", hip)
        _add(poses, f"{side}_knee_flexion", knee)
        # the legs stay vertical in the frontal plane while the pelvis rolls
        _add(poses, f"{side}_hip_abduction", np.deg2rad(1.5) - lateral * roll)
        shoulder, elbow = _arm_angles(phase, params)
        _add(poses, f"{side}_shoulder_flexion", shoulder)
        _add(poses, f"{side}_elbow_flexion", elbow)
        _add(poses, f"{side}_shoulder_abduction", params.shoulder_abduction_rad)
        _add(poses, f"{side}_elbow_carrying", np.deg2rad(6.0))


def _add_planted_legs(poses: np.ndarray, shape: BodyShape, sides: tuple, t: np.ndarray,
                      f_hz: float, yaw) -> None:
    """Keep each stance leg's swing plane fixed in the world while the pelvis turns over it.

    The foot moves sideways in the pelvis frame by -x sin(yaw - yaw at mid stance); ``yaw``
    maps times (T,) to the pelvis yaw; ``poses`` (T, 36) change in place.
    """
    L = shape.lengths
    joints = forward_kinematics(poses, shape)
    forward = root_rotation(poses[:, 3:6])[:, :, 0]
    for side, phase, lateral in sides:
        x_m = np.sum((joints[:, J[f"{side}_ankle"]] - joints[:, J[f"{side}_hip"]]) * forward, -1)
        to_mid = (phase - 0.25 + 0.5) % 1.0 - 0.5  # cycles since mid stance
        turned = yaw(t) - yaw(t - to_mid / f_hz)
        weight = np.clip((0.3 - np.abs(to_mid)) / 0.1, 0.0, 1.0)
        leg_m = L[f"{side}_thigh"] + L[f"{side}_shin"]
        _add(poses, f"{side}_hip_abduction", -lateral * weight * x_m * np.sin(turned) / leg_m)


def walking_poses(params: GaitParameters, n_frames: int, fps: float, rng: np.random.Generator
                  ) -> tuple[np.ndarray, BodyShape]:
    """Poses of a subject walking along a circle around the world origin.

    Parameters
    ----------
    params : GaitParameters
    n_frames : int
        Number of frames T.
    fps : float
        Frame rate, frames per second.
    rng : numpy.random.Generator
        Draws the small perturbations of the joint angles.

    Returns
    -------
    poses : ndarray of shape (T, 36)
        Poses of :mod:`eetrack.geometry.body`; ``forward_kinematics(poses, shape)`` gives the 15
        joints.
    shape : BodyShape
        The subject's segment lengths (:meth:`GaitParameters.body_shape`).
    """
    if n_frames < 1 or not fps > 0:
        raise ValueError(f"need n_frames >= 1 and fps > 0, got {n_frames} and {fps}")
    shape = params.body_shape()
    L = shape.lengths
    t = np.arange(n_frames) / fps
    f_hz = params.stride_frequency_hz
    phase_r = params.start_phase + f_hz * t
    poses = np.zeros((n_frames, N_DOF))
    poses[:, 6:] = _smooth_jitter(n_frames, fps, N_DOF - 6, rng)

    # root: position on the circle, heading tangent to it, pelvis yaw and roll oscillations
    direction = 1.0 if params.counter_clockwise else -1.0
    turn_rad_s = direction * params.speed_m_s / params.circle_radius_m

    def yaw(time: np.ndarray) -> np.ndarray:  # right hip forward at right heel strike
        cycle = 2 * np.pi * (params.start_phase + f_hz * time)
        return (params.start_angle_rad + turn_rad_s * time + direction * np.pi / 2
                + params.pelvis_yaw_rad * np.cos(cycle))

    azimuth = params.start_angle_rad + turn_rad_s * t
    poses[:, 0] = params.circle_radius_m * np.cos(azimuth)
    poses[:, 1] = params.circle_radius_m * np.sin(azimuth)
    roll = -params.pelvis_roll_rad * np.sin(2 * np.pi * phase_r)  # swing side drops
    poses[:, 3] = roll
    poses[:, 5] = yaw(t)
    _add(poses, "waist_twist", -(params.pelvis_yaw_rad + params.torso_twist_rad)
         * np.cos(2 * np.pi * phase_r))
    _add(poses, "waist_flexion", params.trunk_lean_rad)
    _add(poses, "neck_flexion", -0.7 * params.trunk_lean_rad)

    sides = (("l", phase_r + 0.5, 1.0), ("r", phase_r, -1.0))
    _add_limb_swings(poses, params, L, sides, roll, turn_rad_s)
    _add_planted_legs(poses, shape, sides, t, f_hz, yaw)

    # root height: the lower ankle at the ankle height (plus the lift at double support)
    joints = forward_kinematics(poses, shape)
    lowest = np.minimum(joints[:, J["l_ankle"], 2], joints[:, J["r_ankle"], 2])
    lift = params.heel_lift_m * (_bump(phase_r, 0.0, 0.06) + _bump(phase_r, 0.5, 0.06))
    poses[:, 2] = params.ankle_height_m + lift - lowest
    return poses, shape
