"""Physics of insole synthesis on analytic motions (static standing, known rotation rates, pitched feet)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from s2m.motion import MotionClip
from s2m.synth import (
    LAYOUT_RELPATH,
    MAX_OVERRANGE_SAMPLES,
    SynthConfig,
    overrange_samples,
    step_events,
    synthesize,
)
from s2m.synth_force import load_layout
from s2m.synth_imu import ImuParams, mounting_rotation
from s2m.synth_kinematics import GRAVITY_M_S2, angular_rate_body, foot_track

from edge.samples import Side, foot_frame_imu, make_sample
from tests.training.synth_clips import (
    accelerating_clip,
    clip_from,
    foot_pitch_clip,
    heel_pitched_clip,
    spinning_clip,
    standing_clip,
)

MASS_KG = 72.0
BW_N = MASS_KG * GRAVITY_M_S2


@pytest.fixture(scope="module")
def layout_path(shared_dir: Path) -> Path:
    return shared_dir / LAYOUT_RELPATH


def _cfg(layout_path: Path, realistic: bool, **kw: object) -> SynthConfig:
    return SynthConfig(mass_kg=MASS_KG, insole_size=6, layout_path=layout_path, realistic=realistic, **kw)  # type: ignore[arg-type]


def _foot_frame(side: Side, acc: np.ndarray, gyro: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sensor -> right-handed foot frame with the runtime's own mapping, then undo the nominal 11° tilt."""
    out_a, out_g = [], []
    for a, g in zip(acc, gyro, strict=True):
        s = make_sample(side, 0.0, 0, np.concatenate([np.zeros(16), a, g, [0.0, 0.0, 0.0]]))
        fa, fg = foot_frame_imu(s)
        out_a.append(fa)
        out_g.append(fg)
    mount = mounting_rotation(11.0, 0.0)
    return np.array(out_a) @ mount.T, np.array(out_g) @ mount.T


@pytest.mark.parametrize("realistic", [False, True])
def test_synthesize_static_standing_total_force_is_body_weight(layout_path: Path, realistic: bool) -> None:
    rec = synthesize(standing_clip(), _cfg(layout_path, realistic))
    total = rec.force_n.sum(axis=0)[20:-20]
    # Ideal sensor: every sample within 2 %; realistic sensor (noise, gain spread): the standing mean.
    values = total if not realistic else np.array([total.mean()])
    assert np.all(np.abs(values / BW_N - 1.0) <= 0.02), (total.min(), total.max(), BW_N)
    # Symmetric stance: each foot carries half.
    assert np.allclose(rec.force_n[:, 20:-20].mean(axis=1) / BW_N, 0.5, atol=0.02)


def _lifted_standing_clip(lift_m: float) -> MotionClip:
    """Standing, the whole body lifted by ``lift_m`` during the middle second (smooth 0.5 s ramps, 120 fps)."""
    clip = standing_clip(seconds=4.0)
    t = np.arange(clip.positions_m.shape[0]) / clip.fps
    ramp = np.clip(np.minimum(t - 1.0, 3.0 - t) / 0.5, 0.0, 1.0)
    pos = clip.positions_m.copy()
    pos[..., 1] += (lift_m * ramp * ramp * (3.0 - 2.0 * ramp))[:, None]  # smoothstep: no acceleration spike
    return clip_from(pos, clip.fps, "lifted standing")


@pytest.mark.parametrize(("lift_m", "expected_bw"), [(0.003, 1.0), (0.03, 0.0)])
def test_body_weight_stays_on_a_sole_a_few_mm_up_and_is_gone_in_flight(
    layout_path: Path, lift_m: float, expected_bw: float
) -> None:
    """Mocap stance heights wander by a few mm: the weight still goes through the foot; 3 cm up is flight."""
    rec = synthesize(_lifted_standing_clip(lift_m), _cfg(layout_path, False))
    held = (rec.t_s > 1.6) & (rec.t_s < 2.4)
    total = rec.force_n.sum(axis=0)[held] / BW_N
    assert np.all(np.abs(total - expected_bw) <= 0.02), (total.min(), total.max())


def test_synthesize_static_standing_cop_inside_support(layout_path: Path) -> None:
    rec = synthesize(standing_clip(), _cfg(layout_path, True))
    layout = load_layout(layout_path, 6)
    cop = rec.cop[:, 20:-20]
    lo, hi = layout.centres.min(axis=0), layout.centres.max(axis=0)
    assert np.all(cop >= lo - 1e-9) and np.all(cop <= hi + 1e-9)
    # Quiet standing loads the rear foot: CoP behind the insole centre, not at a border.
    assert np.all((cop[..., 0] > -0.35) & (cop[..., 0] < 0.1)), (cop[..., 0].min(), cop[..., 0].max())


def test_synthesize_force_and_cop_follow_moticon_definitions(layout_path: Path) -> None:
    rec = synthesize(standing_clip(), _cfg(layout_path, True))
    layout = load_layout(layout_path, 6)
    force = rec.pressure_ncm2 @ layout.areas_cm2
    assert np.all(np.abs(force - rec.force_n) <= 0.5 + 1e-6)
    pa = rec.pressure_ncm2 * layout.areas_cm2
    cop = (pa @ layout.centres) / pa.sum(-1, keepdims=True)
    loaded = rec.force_n >= 50.0
    assert np.allclose(rec.cop[loaded], cop[loaded], atol=1e-9)


def test_synthesize_low_force_reports_cop_zero(layout_path: Path) -> None:
    rec = synthesize(heel_pitched_clip(-35.0), _cfg(layout_path, True))
    low = rec.force_n < 50.0
    assert np.all(rec.cop[low] == 0.0)


def test_synthesize_static_foot_reads_one_g_on_sensor_z(layout_path: Path) -> None:
    rec = synthesize(standing_clip(), _cfg(layout_path, False))
    for side in Side:
        acc = rec.acc_g[side.index, 20:-20]
        # The tilted sensor: X = -sin 11° (real files: about -0.19 g), Z = cos 11°.
        assert np.allclose(acc, [-np.sin(np.radians(11.0)), 0.0, np.cos(np.radians(11.0))], atol=2e-3)
        foot_acc, _ = _foot_frame(side, acc, rec.gyro_dps[side.index, 20:-20])
        assert np.allclose(foot_acc, [0.0, 0.0, 1.0], atol=2e-3)


@pytest.mark.parametrize("rate_dps", [45.0, -120.0])
def test_synthesize_spinning_body_reads_yaw_rate_on_gyro(layout_path: Path, rate_dps: float) -> None:
    rec = synthesize(spinning_clip(rate_dps), _cfg(layout_path, False))
    for side in Side:
        mid = slice(50, -50)
        _, gyro = _foot_frame(side, rec.acc_g[side.index, mid], rec.gyro_dps[side.index, mid])
        assert np.allclose(gyro[:, 2], rate_dps, atol=0.5), (side, gyro[:, 2].min(), gyro[:, 2].max())
        assert np.all(np.abs(gyro[:, :2]) < 0.5)


def test_synthesize_toe_down_rotation_reads_plus_gyro_y(layout_path: Path) -> None:
    rate = 60.0
    # Pure pitch: the subtalar inversion coupling off, so only gyro Y may move.
    rec = synthesize(foot_pitch_clip(rate, seconds=1.0), _cfg(layout_path, False, inversion_per_pitch=0.0))
    gyro = rec.gyro_dps[Side.LEFT.index, 115:180]  # inside the rotation (0.15-0.8 s after its start)
    assert np.allclose(gyro[:, 1], rate, atol=1.0), (gyro[:, 1].min(), gyro[:, 1].max())
    assert np.all(np.abs(gyro[:, [0, 2]]) < 1.0)
    still = rec.gyro_dps[Side.RIGHT.index, 20:-20]
    assert np.all(np.abs(still) < 0.1)


@pytest.mark.parametrize(("toe_up_deg", "cop_range"), [(15.0, (-0.45, -0.25)), (-20.0, (0.1, 0.45))])
def test_synthesize_pitched_foot_loads_heel_or_forefoot(
    layout_path: Path, toe_up_deg: float, cop_range: tuple[float, float]
) -> None:
    rec = synthesize(heel_pitched_clip(toe_up_deg), _cfg(layout_path, False))
    cop_x = rec.cop[Side.LEFT.index, -40:-20, 0]
    assert np.all((cop_x > cop_range[0]) & (cop_x < cop_range[1])), cop_x


def test_synthesize_quantisation_steps(layout_path: Path) -> None:
    rec = synthesize(spinning_clip(30.0), _cfg(layout_path, True))
    assert np.allclose(rec.pressure_ncm2 / 0.25, np.round(rec.pressure_ncm2 / 0.25), atol=1e-9)
    assert np.allclose(rec.acc_g * 2048.0, np.round(rec.acc_g * 2048.0), atol=1e-6)
    assert np.allclose(rec.gyro_dps / 0.07, np.round(rec.gyro_dps / 0.07), atol=1e-6)
    assert np.array_equal(rec.force_n, np.round(rec.force_n))
    assert rec.rate_hz == 100.0 and np.allclose(np.diff(rec.t_s), 0.01)


def test_synthesize_realistic_sensor_has_noise_and_bias(layout_path: Path) -> None:
    rec = synthesize(standing_clip(), _cfg(layout_path, True))
    gyro = rec.gyro_dps[:, 20:-20]
    assert np.all(gyro.std(axis=1) > 0.05)  # white noise
    assert np.any(np.abs(gyro.mean(axis=1)) > 0.2)  # some bias on some axis


def test_synthesize_same_seed_same_output_other_seed_differs(layout_path: Path) -> None:
    clip = spinning_clip(30.0)
    a = synthesize(clip, _cfg(layout_path, True, seed=3))
    b = synthesize(clip, _cfg(layout_path, True, seed=3))
    c = synthesize(clip, _cfg(layout_path, True, seed=4))
    assert np.array_equal(a.channels(), b.channels()) and np.array_equal(a.present, b.present)
    assert not np.array_equal(a.channels(), c.channels())


def test_synth_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="mass_kg"):
        SynthConfig(mass_kg=5.0)
    with pytest.raises(ValueError, match="insole_size"):
        SynthConfig(insole_size=12)


def test_synthesize_toe_down_rotation_inverts_the_foot(layout_path: Path) -> None:
    """Subtalar coupling: inversion grows with |pitch|. This clip's foot starts toe-up (as at heel strike) and
    plantarflexes toward flat, so the left foot everts: + roll rate about its X axis (lateral edge up)."""
    rate, k = 60.0, 0.35
    rec = synthesize(foot_pitch_clip(rate, seconds=1.0), _cfg(layout_path, False, inversion_per_pitch=k))
    mid = slice(115, 160)
    _, gyro = _foot_frame(Side.LEFT, rec.acc_g[0, mid], rec.gyro_dps[0, mid])
    assert np.allclose(gyro[:, 0], k * rate, rtol=0.15), (gyro[:, 0].min(), gyro[:, 0].max())
    assert np.allclose(gyro[:, 1], rate, rtol=0.1)


@pytest.mark.parametrize("side", [Side.LEFT, Side.RIGHT])
def test_foot_progression_offset_turns_the_insole_toe_out_in_the_sole_plane(
    layout_path: Path, side: Side
) -> None:
    """The same forward push seen by an insole turned 10° toe-out: the specific force's sole-plane components
    rotate by the turn (left foot: X toward body left, so its Y reads -sin 10° of the push), Z is unchanged."""
    clip, k, mid = accelerating_clip(2.0), (0 if side is Side.LEFT else 1), slice(80, 160)
    straight = synthesize(clip, _cfg(layout_path, False))
    turned = synthesize(clip, _cfg(layout_path, False, foot_progression_offset_deg=10.0))
    a0, g0 = _foot_frame(side, straight.acc_g[k, mid], straight.gyro_dps[k, mid])
    a1, g1 = _foot_frame(side, turned.acc_g[k, mid], turned.gyro_dps[k, mid])
    assert np.allclose(a0[:, 0], 2.0 / GRAVITY_M_S2, atol=0.01) and np.allclose(a0[:, 1], 0.0, atol=0.02)
    turn = np.radians(10.0) * (1.0 if side is Side.LEFT else -1.0)
    assert np.allclose(a1[:, 0], np.cos(turn) * a0[:, 0] + np.sin(turn) * a0[:, 1], atol=2e-3)
    assert np.allclose(a1[:, 1], -np.sin(turn) * a0[:, 0] + np.cos(turn) * a0[:, 1], atol=2e-3)
    assert np.allclose(a1[:, 2], a0[:, 2], atol=2e-3) and np.allclose(g1, g0, atol=0.2)
    assert np.allclose(turned.force_n, straight.force_n, atol=2.0)  # the sole stays flat on the floor
    with pytest.raises(ValueError, match="foot_progression_offset_deg"):
        SynthConfig(foot_progression_offset_deg=45.0)


def test_impact_pulse_arrests_the_touchdown_velocity() -> None:
    from s2m.synth_imu import ImuParams, impact_pulse

    params = ImuParams()
    for v0 in (0.2, 0.5, 1.0):
        pulse = impact_pulse(v0, 100.0, params)
        dv = pulse.sum() / 100.0
        # The integral is the arrested velocity plus a small rebound (damped, unilateral contact).
        assert v0 <= dv <= 1.5 * v0, (v0, dv)
        assert np.all(pulse >= 0.0) and pulse.size <= 6  # over within ~50 ms at 20 Hz
    # Known touchdown speed 0.5 m/s: a heel-pad/shoe spring at 20 Hz, zeta 0.4 starts at 2 zeta w v0 = 50 m/s^2
    # and peaks ~8 % above (~5.5 g at the heel); averaged over a 10 ms sample it reads 2-4 g.
    peak = impact_pulse(0.5, 100.0, params).max() / GRAVITY_M_S2
    assert 2.0 <= peak <= 4.0, peak
    fine = impact_pulse(0.5, 1000.0, params).max()
    assert 1.0 <= fine / (2 * 0.4 * 2 * np.pi * 20.0 * 0.5) <= 1.15, fine


def test_impact_transient_on_flat_foot_is_up_the_sole_normal() -> None:
    from s2m.synth_imu import ImuParams, impact_pulse, impact_transients

    params = ImuParams()
    n, rate = 50, 100.0
    # Flat foot: foot X = world X, foot Y (left) = world -Z, foot Z (sole normal) = world Y (up).
    rot = np.repeat(np.stack([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]], axis=1)[None], n, axis=0)
    acc, gyro = impact_transients(n, np.array([10]), np.array([[0.0, -0.5, 0.0]]), rot, rate, params)
    expect = impact_pulse(0.5, rate, params) * params.impact_transmission / GRAVITY_M_S2
    assert np.allclose(acc[10 : 10 + expect.size, 2], expect)  # sole normal (foot Z = world up)
    assert np.allclose(acc[:, :2], 0.0) and np.all(acc[:10] == 0.0) and np.all(gyro == 0.0)


def test_smooth_derivative_is_exact_on_polynomials_and_damps_jitter() -> None:
    from s2m.synth_kinematics import smooth_derivative

    rate = 100.0
    t = np.arange(200) / rate
    x = np.stack([0.3 + 1.2 * t - 2.0 * t**2, np.sin(0.0 * t), 4.0 * t], axis=1)  # (T, 3) metres
    v = smooth_derivative(x, rate)
    assert np.allclose(v, np.stack([1.2 - 4.0 * t, 0.0 * t, 4.0 + 0.0 * t], axis=1), atol=1e-9)
    # White position jitter: the SG derivative has a fraction of the finite difference's noise gain.
    jitter = np.random.default_rng(0).normal(0.0, 1e-3, (2000, 1))
    raw = np.gradient(np.gradient(jitter, 1 / rate, axis=0), 1 / rate, axis=0)
    smooth = smooth_derivative(smooth_derivative(jitter, rate), rate)
    assert smooth.std() < 0.25 * raw.std(), (smooth.std(), raw.std())


def _jittery_standing_clip(jitter_m: float) -> MotionClip:
    from tests.training.synth_clips import clip_from

    clip = standing_clip()
    noise = np.random.default_rng(1).normal(0.0, jitter_m, clip.positions_m.shape)
    return clip_from(clip.positions_m + noise, clip.fps, "jittery standing")


def test_standing_foot_with_mocap_jitter_reads_gravity_only(layout_path: Path) -> None:
    """A planted foot is still: 1 mm of joint jitter (CMU-like) must not read as acceleration on the sensor."""
    clip = _jittery_standing_clip(0.001)
    held = synthesize(clip, _cfg(layout_path, False))
    raw = synthesize(clip, _cfg(layout_path, False, imu=ImuParams(still_m_s=0.0, moving_m_s=0.0)))
    tilt = np.radians(11.0)
    for side in Side:
        acc = held.acc_g[side.index, 20:-20]
        # Tilted sensor at rest: X = -sin 11°, Z = cos 11°, |acc| = 1 g.
        assert np.allclose(acc.mean(axis=0), [-np.sin(tilt), 0.0, np.cos(tilt)], atol=5e-3)
        assert np.allclose(np.linalg.norm(acc, axis=1), 1.0, atol=0.02)
        assert acc.std(axis=0).max() < 0.5 * raw.acc_g[side.index, 20:-20].std(axis=0).max()


def test_velocity_hold_keeps_swing_acceleration(layout_path: Path) -> None:
    """The stance hold acts only below ``moving_m_s``: a sensor point moving at 2 m/s with 10 m/s^2 keeps it."""
    from s2m.synth_force import IMU_XY_NORM
    from s2m.synth_imu import ideal_imu
    from s2m.synth_kinematics import FootTrack

    rate, n = 100.0, 60
    t = np.arange(n) / rate
    layout = load_layout(layout_path, 6)
    # Flat foot (foot X = world X, Y = world -Z, Z = world Y) moving forward: x = 2 t + 5 t^2.
    rot = np.repeat(np.stack([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]], axis=1)[None], n, axis=0)
    ankle = np.stack([2.0 * t + 5.0 * t**2, np.full(n, 0.08), np.zeros(n)], axis=1)
    foot = FootTrack(Side.RIGHT, rot, ankle, ankle + [0.15, -0.05, 0.0], np.zeros(n), 0.08, 0.16)
    acc, _ = ideal_imu(foot, layout, rate, ImuParams())
    assert IMU_XY_NORM[0] < 0.0  # the sensor point is not the ankle, but it moves rigidly with it here
    assert np.allclose(acc[5:-5], [10.0 / GRAVITY_M_S2, 0.0, 1.0], atol=1e-6)


def test_impact_above_the_mocap_cutoff_keeps_the_foot_stopped_once() -> None:
    """With the mocap cut-off the impact only sharpens the touchdown: the net velocity change is ~0 (the
    smoothed trajectory already stops the foot). A 20 Hz heel-pad resonance lies only partly above a 16 Hz
    mocap band: a bit under half of the pulse's peak is what the mocap misses and gets added."""
    from s2m.synth_imu import impact_pulse, impact_transients

    params = ImuParams()
    n, rate = 80, 100.0
    rot = np.repeat(np.stack([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]], axis=1)[None], n, axis=0)
    v = np.array([[0.0, -0.5, 0.0]])
    full, _ = impact_transients(n, np.array([40]), v, rot, rate, params)
    sharp, _ = impact_transients(n, np.array([40]), v, rot, rate, params, mocap_cutoff_hz=16.0)
    dv_full = full[:, 2].sum() / rate * GRAVITY_M_S2
    dv_sharp = sharp[:, 2].sum() / rate * GRAVITY_M_S2
    assert np.isclose(dv_full, impact_pulse(0.5, rate, params).sum() / rate * params.impact_transmission)
    assert abs(dv_sharp) < 0.05 * dv_full, (dv_sharp, dv_full)
    assert 0.35 * full[40:43, 2].max() < sharp[40:43, 2].max() < 0.6 * full[40:43, 2].max()


def test_zmp_tilt_moves_the_cop_to_the_zmp_within_the_touching_cells() -> None:
    """A foot alone carries the body with its CoP at the ZMP; a ZMP beyond the touching cells stops at the
    outermost one, a lifted cell stays unloaded, and strength 0 leaves the contact geometry as it was."""
    from s2m.synth_force import zmp_tilted_weights

    x = np.linspace(-0.12, 0.12, 16)  # cell centres along the foot, metres
    points = np.zeros((4, 16, 3))
    points[:, :, 0] = x
    fwd = np.tile([1.0, 0.0, 0.0], (4, 1))
    weights = np.ones((4, 16))
    weights[:, -1] = 1e-6  # the toe cell is lifted (the soft contact's tail)
    zmp = np.zeros((4, 3))
    zmp[:, 0] = [0.05, -0.08, 0.5, 0.05]
    out = zmp_tilted_weights(weights, points, fwd, zmp, np.array([1.0, 1.0, 1.0, 0.0]))
    cop = (out * x).sum(1) / out.sum(1)
    assert np.allclose(out.sum(1), weights.sum(1))
    assert abs(cop[0] - 0.05) < 1e-4 and abs(cop[1] + 0.08) < 1e-4, cop
    assert abs(cop[2] - x[-2]) < 1e-3, cop  # pinned at the last touching cell, not the lifted one
    assert out[2, -1] < 1e-3 and np.allclose(out[3], weights[3])


def _leg_rotating_toe_down(rate_dps: float, rate_hz: float = 100.0) -> dict[str, np.ndarray]:
    """Left leg joints (T, 3): 0.5 s flat on the floor, then the whole leg turning rigidly about the body-left
    axis through the ankle, toe down, from flat to 150 deg of pitch: the foot points straight down halfway."""
    still, turning = int(0.5 * rate_hz), int(150.0 / rate_dps * rate_hz)
    angle = np.radians(np.concatenate([np.zeros(still), rate_dps * np.arange(turning) / rate_hz]))
    c, s, z = np.cos(angle), np.sin(angle), np.zeros_like(angle)
    ankle = np.array([0.09, 0.08, 0.0])
    foot = np.stack([z, -s, c], axis=1) * 0.15  # flat: toward +Z (forward); + angle turns it toward -Y
    shank = np.stack([z, c, s], axis=1) * 0.42  # flat: straight up
    hip = ankle + shank + np.array([0.0, 0.42, 0.0])
    return {"LeftUpLeg": hip, "LeftLeg": ankle + shank, "LeftFoot": np.repeat(ankle[None], angle.size, 0),
            "LeftToeBase": ankle + foot}  # fmt: skip


def test_sole_frame_follows_a_foot_turning_through_vertical_without_a_flip() -> None:
    """Where the foot points straight down "level across" is undefined (it flips 180 deg as the toe passes
    under the ankle): the sole frame must turn only as the bones do, at the leg's 150 deg/s about its own Y."""
    rate_dps, rate_hz = 150.0, 100.0
    track = foot_track(Side.LEFT, _leg_rotating_toe_down(rate_dps, rate_hz), rate_hz, roll_gain=0.5,
                       inversion_per_pitch=0.35)  # fmt: skip
    r = track.rotation
    step = np.einsum("tba,tbc->tac", r[:-1], r[1:])
    step_deg = np.degrees(np.arccos(np.clip((np.trace(step, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)))
    # The bones turn 1.5 deg per sample; the subtalar coupling (0.35 rad per rad of pitch, clipped) adds a
    # little roll while the foot leaves flat. A flip would read up to 180 deg in one sample.
    assert step_deg.max() < 2.5, (step_deg.argmax(), step_deg.max())
    omega = np.degrees(angular_rate_body(r, rate_hz))[60:-5]
    assert np.all(np.linalg.norm(omega, axis=1) < 1.6 * rate_dps)


def test_overrange_samples_counts_turns_beyond_the_gyro_range() -> None:
    """A 150 deg/s turn is inside the 2000 deg/s full scale; a 90 deg flip in one 10 ms sample is not."""
    t = np.arange(200) / 100.0
    half = np.radians(150.0) * t / 2.0
    quat = np.stack([np.cos(half), np.zeros_like(t), np.sin(half), np.zeros_like(t)], axis=-1)
    both = np.stack([quat, quat])
    assert overrange_samples(both, 100.0) == 0
    flipped = both.copy()
    flipped[1, 100:] = np.stack([np.cos(half[100:] + np.pi / 4), 0 * t[100:], np.sin(half[100:] + np.pi / 4),
                                 0 * t[100:]], axis=-1)  # fmt: skip
    assert overrange_samples(flipped, 100.0) == 1
    assert MAX_OVERRANGE_SAMPLES >= 1


def test_step_events_alternate_strike_and_toe_off_through_short_blips() -> None:
    """Real exports alternate 11/15 (21/25) strictly. A heel bounce in stance (force drops below the off
    threshold for 40 ms, as 12_02's first left touchdown does: 115 N, 14 N, 190 N) is one contact, and a 50 ms
    toe scuff in swing is no contact: neither may give a second strike or a second toe off."""
    force = np.zeros(200)
    force[20:25] = 120.0  # touchdown ...
    force[25:29] = 10.0  # ... bounce below the off threshold (18 N) for 4 samples ...
    force[29:80] = 500.0  # ... and the stance
    force[100:105] = 60.0  # a 50 ms scuff in swing, 20 samples after toe off
    force[130:180] = 500.0  # the next contact
    codes = step_events(np.stack([force, force]), 30.0, 100.0)
    for k, strike in enumerate((11, 21)):
        at = np.flatnonzero(codes[k])
        assert list(codes[k, at]) == [strike, strike + 4, strike, strike + 4], (at, codes[k, at])
        assert list(at) == [20, 80, 130, 180]
