"""One typed config tree (STYLE R3): defaults in code, override files in TOML, CLI overrides ``section.key=value``.

Each stage's constructor takes only its own sub-config. Unknown keys and wrongly typed values are errors that
name the file, the key, the value and what was expected.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import math
import re
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from edge.errors import ConfigError


@dataclass(frozen=True)
class SourceConfig:
    """Where insole samples come from."""

    # serial:PORT | udp:PORT | udp:HOST:PORT | replay:FILE ; empty = the bundled recording.
    url: str = ""
    speed: float = 1.0  # replay/sim pacing: N x real time; 0 = as fast as possible
    # OpenGo's UDP timestamp unit is undocumented (MOTICON_FORMATS.md §2.1); receivers treat it as ms.
    udp_time_scale_s: float = 0.001
    udp_rate_hz: float = 100.0  # nominal stream rate, to number samples from their timestamps

    def __post_init__(self) -> None:
        _check(self.speed >= 0.0, "source.speed", self.speed, "a number >= 0 (0 = as fast as possible)")
        _check(self.udp_time_scale_s > 0.0, "source.udp_time_scale_s", self.udp_time_scale_s, "> 0 (s per unit)")
        _check(0.0 < self.udp_rate_hz <= 1000.0, "source.udp_rate_hz", self.udp_rate_hz, "0 < Hz <= 1000")


@dataclass(frozen=True)
class SerialConfig:
    """The firmware-bridge serial link (see firmware_bridge/PROTOCOL.md)."""

    baud: int = 921600
    sample_rate_hz: int = 100  # requested from the bridge at connect time
    hello_timeout_s: float = 2.0  # wait for the bridge's hello before giving up on this attempt
    reconnect_period_s: float = 0.25  # how often to retry opening a vanished port
    read_chunk_bytes: int = 4096

    def __post_init__(self) -> None:
        _check(self.baud > 0, "serial.baud", self.baud, "a positive baud rate")
        _check(1 <= self.sample_rate_hz <= 1000, "serial.sample_rate_hz", self.sample_rate_hz, "1..1000")
        _check(self.hello_timeout_s > 0.0, "serial.hello_timeout_s", self.hello_timeout_s, "> 0")
        _check(self.reconnect_period_s > 0.0, "serial.reconnect_period_s", self.reconnect_period_s, "> 0")
        _check(self.read_chunk_bytes > 0, "serial.read_chunk_bytes", self.read_chunk_bytes, "> 0")


@dataclass(frozen=True)
class OrientationConfig:
    """Per-foot AHRS and stance detection."""

    gain: float = 0.5  # AHRS complementary gain (imufusion); lower trusts the gyro more
    acceleration_rejection_deg: float = 10.0
    recovery_trigger_period_s: float = 5.0
    contact_force_n: float = 30.0  # stance when total force exceeds this (N)
    stance_gyro_dps: float = 45.0  # ... and the foot rotates slower than this (zero-velocity update)
    bias_time_constant_s: float = 2.0  # gyro-bias re-estimation while in stance
    # ... only from stance samples this close to the bias per axis: above real rolls' noise floor but wide
    # enough for the LSM6DSL zero-rate offsets we see (one insole reads -2.3/-3.4/+2.4 dps standing).
    bias_threshold_dps: float = 6.0
    bias_settle_s: float = 0.5  # ... and only after the foot has been that still this long (not mid-stride)
    heading_hold_dps: float = 5.0  # stance and |gyro| below this: yaw rate is residual bias, not integrated
    calibration_s: float = 1.0  # standing calibration length (both feet flat, facing forward)
    calibration_gyro_dps: float = 10.0  # 'quiet' for calibration: both feet loaded, |gyro - bias| below
    auto_calibrate: bool = True  # calibrate on the first calibration_s of quiet standing on both feet
    remove_mount_tilt: bool = True  # calibration also zeroes the sensor's tilt in the shoe (~11 deg)
    sample_rate_hz: float = 100.0  # nominal rate for imufusion's sample-counted settings; dt is from t_s
    max_gap_s: float = 0.25  # a longer dt is integrated as one nominal period (gyro unknown in the gap)
    gyroscope_range_dps: float = 2000.0  # LSM6DSL full scale: beyond it imufusion re-converges

    def __post_init__(self) -> None:
        _check(self.gain >= 0.0, "orientation.gain", self.gain, "a number >= 0")
        for key in ("acceleration_rejection_deg", "recovery_trigger_period_s", "stance_gyro_dps", "bias_threshold_dps",
                    "heading_hold_dps", "calibration_gyro_dps", "gyroscope_range_dps"):  # fmt: skip
            _check(getattr(self, key) > 0.0, f"orientation.{key}", getattr(self, key), "> 0")
        _check(self.bias_settle_s >= 0.0, "orientation.bias_settle_s", self.bias_settle_s, ">= 0")
        _check(self.contact_force_n >= 0.0, "orientation.contact_force_n", self.contact_force_n, ">= 0")
        tau_s, rate_hz = self.bias_time_constant_s, self.sample_rate_hz
        _check(tau_s > 0.0, "orientation.bias_time_constant_s", tau_s, "> 0")
        _check(0.0 < rate_hz <= 2000.0, "orientation.sample_rate_hz", rate_hz, "0 < rate <= 2000")
        _check(self.max_gap_s > 0.0, "orientation.max_gap_s", self.max_gap_s, "> 0")
        _check(self.calibration_s >= 0.0, "orientation.calibration_s", self.calibration_s, ">= 0")


@dataclass(frozen=True)
class OdometryConfig:
    """Foot odometry (edge/foot_odometry.py) and the root's fusion with it (edge/root_fusion.py)."""

    # An unloaded foot is also at zero velocity when it is this still (sitting, a foot held in the air).
    still_gyro_dps: float = 10.0
    still_acc_g: float = 0.05
    still_settle_s: float = 0.2  # ... for this long: mid-swing passes through both for an instant at full speed
    # A stance sample (loaded, not rolling) is zero velocity only with |world acc| below this, and after
    # stance_settle_s of them: a heel touching down at 1 m/s is loaded before it stops (measured on synthetic
    # walks: 3.6 % stride error either way, dance strides 41 % -> 19 %).
    stance_acc_g: float = 0.3
    stance_settle_s: float = 0.03
    max_swing_s: float = 1.5  # a foot moving longer than this is not dead-reckoned (its landing re-anchors)
    # A landing whose integrated velocity is further than this from 0 was not a real landing, or the swing's
    # integration failed: not trusted. Real fast walking lands with up to ~1.1 m/s of error (the AHRS's tilt
    # under 10 g swings), which the de-drift takes out (1.8 m strides, both feet agreeing).
    max_landing_error_m_s: float = 2.0
    # Running: a loaded contact without a zero-velocity stance (a running foot in contact never turns slower
    # than ~50-100 deg/s) gets its zero-velocity update at its quietest sample, found when the foot lifts
    # (gaitmap's minimum-velocity event): the one of least (|gyro| / contact_gyro_dps)^2 + (|world acc| /
    # contact_acc_g)^2, in a contact of at least contact_min_s (shorter ones are touches, not steps).
    contact_zv: bool = True
    contact_min_s: float = 0.1
    contact_gyro_dps: float = 100.0
    contact_acc_g: float = 1.0
    # After such a late update the track is "fixed" (as good as a stance's) for this long: at least one
    # 30 Hz frame, so the root fusion and the stride tracker see it.
    fix_hold_s: float = 0.05
    fusion: bool = True  # the root follows the feet's odometry on long time scales, the regressor on short
    # Complementary-filter time constant of that pull; tuned on the validation walks (0.05 / 0.1 / 0.2 / 0.3 / 1 s:
    # MRPE 11.8 / 12.0 / 12.2 / 12.4 / 13.2 cm, jitter 517 / 452 / 433 / 429 / 426 m/s^3; without: 14.0, 426).
    fusion_tau_s: float = 0.3
    # The regressor's horizontal steps scaled by a speed scale that each stride measures (edge/root_fusion.py):
    # the weight of a stride is multiplied by fusion_scale_forget at every later one (0.8: ~5 strides of memory),
    # the scale starts at 1 with the weight of a fusion_scale_prior_m stride, and stays in [min, max].
    fusion_speed_scale: bool = True
    fusion_scale_forget: float = 0.8
    fusion_scale_prior_m: float = 0.5
    fusion_scale_min: float = 0.8
    fusion_scale_max: float = 1.25
    # A foot in the air, still dead-reckoned from its last stance, moves its estimate of the regressor's error
    # this share of the way to what its odometry and the pose's swinging foot say (0: held from its last stance),
    # on its unloaded frames only. 0.5 chosen on the validation walks and the real walks' path sway
    # (edge/root_fusion.py).
    fusion_swing_weight: float = 0.5
    # ... unless the swing's measured change since lift-off exceeds this: then it is a diverging integral (a dance
    # foot sliding or pivoting while its odometry reckons it in the air), taken back whole. The held-out
    # locomotion's swings stay within 0.4 m; 0.25 and 0.5 also cut useful dance swings (edge/root_fusion.py).
    fusion_swing_max_m: float = 1.0
    # The insole IMU sits in the midfoot: this fraction of the way from the ankle joint to the toe base.
    imu_ankle_to_toe: float = 0.4
    # The root holds still where the feet say the body cannot be travelling (edge/pose_stream.py): both feet at
    # zero velocity for hold_still_s (quiet standing; walking's double support is shorter), or neither foot on
    # the ground for hold_airborne_s (sitting, lying: no jump or running flight lasts that long). Otherwise the
    # regressor's small bias integrates: 1.3 cm/s of root drift while standing at a stream's start, and the
    # avatar sinking 6.5 cm/min through the floor while sitting. 0 = off.
    hold_still_s: float = 0.5
    hold_airborne_s: float = 1.0

    def __post_init__(self) -> None:
        for key in ("still_gyro_dps", "still_acc_g", "stance_acc_g", "max_landing_error_m_s", "contact_gyro_dps",
                    "contact_acc_g", "contact_min_s", "fix_hold_s"):  # fmt: skip
            _check(getattr(self, key) > 0.0, f"odometry.{key}", getattr(self, key), "> 0")
        for key in ("still_settle_s", "stance_settle_s"):
            _check(getattr(self, key) >= 0.0, f"odometry.{key}", getattr(self, key), ">= 0")
        _check(self.max_swing_s > 0.0, "odometry.max_swing_s", self.max_swing_s, "> 0")
        for key in ("hold_still_s", "hold_airborne_s"):
            _check(getattr(self, key) >= 0.0, f"odometry.{key}", getattr(self, key), ">= 0 (0 = off)")
        _check(self.fusion_tau_s > 0.0, "odometry.fusion_tau_s", self.fusion_tau_s, "> 0")
        _check(0.0 <= self.fusion_scale_forget <= 1.0, "odometry.fusion_scale_forget", self.fusion_scale_forget, "0..1")
        _check(self.fusion_scale_prior_m > 0.0, "odometry.fusion_scale_prior_m", self.fusion_scale_prior_m, "> 0")
        _check(0.0 < self.fusion_scale_min <= 1.0 <= self.fusion_scale_max, "odometry.fusion_scale_min/max",
               (self.fusion_scale_min, self.fusion_scale_max), "0 < min <= 1 <= max")  # fmt: skip
        _check(0.0 <= self.fusion_swing_weight <= 1.0, "odometry.fusion_swing_weight", self.fusion_swing_weight, "0..1")
        _check(self.fusion_swing_max_m > 0.0, "odometry.fusion_swing_max_m", self.fusion_swing_max_m, "> 0")
        _check(0.0 <= self.imu_ankle_to_toe <= 1.0, "odometry.imu_ankle_to_toe", self.imu_ankle_to_toe, "0..1")


@dataclass(frozen=True)
class WindowConfig:
    """Alignment of both feet onto the model clock and the ring buffer of windows."""

    rate_hz: float = 30.0  # model / output rate
    window_frames: int = 60  # frames per model window
    capacity_frames: int = 600  # ring-buffer capacity (bounded memory)
    stale_after_s: float = 0.1  # a foot missing for this long (in the other foot's data time) is marked stale

    def __post_init__(self) -> None:
        _check(0.0 < self.rate_hz <= 200.0, "window.rate_hz", self.rate_hz, "0 < rate <= 200")
        _check(self.window_frames >= 1, "window.window_frames", self.window_frames, ">= 1")
        _check(
            self.capacity_frames >= self.window_frames,
            "window.capacity_frames",
            self.capacity_frames,
            f">= window.window_frames ({self.window_frames})",
        )
        _check(self.stale_after_s > 0.0, "window.stale_after_s", self.stale_after_s, "> 0")


@dataclass(frozen=True)
class ModelConfig:
    """The pose model artifact and its streaming schedule (edge/model.py, edge/pose_stream.py)."""

    dir: str = ""  # model directory holding manifest.json; "" = models/default in the repository
    steps: int = 2  # DDIM denoising steps K per hop (docs/results/streaming.md: K=2 is the best few-step)
    hop_frames: int = 5  # a new window is run every hop_frames frames; each run emits hop_frames poses
    lookahead_frames: int = (
        5  # the newest pose is for window frame W-1-lookahead (future context, adds latency)
    )
    threads: int = 1  # onnxruntime intra-op threads per graph
    precision: Literal["float", "int8"] = (
        "int8"  # the manifest's dynamically quantized graphs: ~1.2x faster, +0.1 cm
    )
    noise_seed: int = 0  # the fixed initial noise x_T (drawn once, reused every hop: deterministic output)
    # A stream's first window (no history) has no past for its first frames,
    # where both models read worst (the displacement regressor's first 10 frames 2x its middle's error). When
    # the window's foot forces repeat with a stride period (autocorrelation >= cold_start_min_corr at a lag of
    # 0.4-1.5 s), its first frames are first reconstructed with cold_start_past_frames frames of that
    # periodic gait copied before them as their past (edge/pose_stream.py; at most window_frames -
    # lookahead_frames - hop_frames - 1, so that the next window still has the frames it emits as history); 0 = off.
    cold_start_past_frames: int = 25
    cold_start_min_corr: float = 0.7
    # A stream that ends before its first full window (a short replay or take, or the end after a device clock
    # reset) is read once, padded with its last frame as the model was trained on takes shorter than the window
    # (edge/pose_stream.py): with at least this many frames; fewer give no poses (logged). 16 (0.53 s): the
    # shortest training take; held-out takes' first 16 frames read that way: locomotion MPJPE_legs 5.3 cm (3.4
    # inside the whole stream), 6.2 at 10 frames, 7.5 at 5, 10.4 at 1.
    min_stream_frames: int = 16
    # ... and where that short stream's feet keep a gait (a stride period from its force's autocorrelation, as
    # above, or from its heel strikes), its padding is that gait instead of its frozen last frame: the
    # denoiser reads the n frames with a periodic past and future around them, as inside a walk
    # (edge/pose_stream.py, periodic_extension_index; the root regressor keeps the plain padding). Held-out
    # test runs (all 20 shorter than the window): MPJPE_legs 4.74 -> 4.18 cm, MPJVE_legs 52.0 -> 43.0 cm/s
    # (docs/results/ablation.md, session 29).
    short_stream_periodic: bool = True
    # A stream's end (finish(): the last window also emits its last lookahead_frames frames, the newest with no
    # future): where that window's forces keep a gait (the cold start's test above) that goes on through those
    # frames (they repeat the stride before them, some foot's force still moving), and it keeps at least a hop of
    # history past them, those frames read the gait's continuation as their future instead of the window's edge:
    # the window moves on by lookahead_frames frames, the last of them copied one stride back (edge/pose_stream.py). Paired, the shipped
    # model: validation walks MPJVE_legs -0.49 +- 0.16 cm/s, drift -0.07 +- 0.06 %; held-out walks MPJVE_legs
    # -0.42 +- 0.12 cm/s, drift +0.02 +- 0.04 % (docs/results/ablation.md, session 32).
    stream_end_periodic: bool = True
    # Mirror average (edge/model_frame.py, edge/pose_stream.py): each window is also read as its left/right
    # mirror image and the two answers, the second mirrored back, averaged. The root's (mirror_root) costs one
    # more displacement pass (~0.6 ms). The pose's (mirror_pose) costs a second encoder + denoiser pass: on a
    # second thread where the process has >= 2 CPUs (about the latency of one pass), else after the first (twice
    # it). "auto": on with >= 2 CPUs only, so a one-core runtime keeps its latency; "on": always; "off": never.
    # Held-out test takes, both on: MPJPE_legs 5.50 -> 5.02 cm, MPJVE_legs 37.4 -> 33.8 cm/s, jitter 577 -> 490
    # m/s^3, MRPE 12.5 -> 11.9 cm (docs/results/ablation.md, session 21).
    mirror_pose: Literal["auto", "on", "off"] = "auto"
    mirror_root: bool = True
    # Hop cross-fade (edge/pose_stream.py): a window's new frames fade in from the last window's estimate of
    # them (its lookahead) to its own, so the stream does not step at every hop seam. Held-out walks, the seam
    # frame's leg velocity error 24 -> 19 cm/s (the others 18); docs/results/ablation.md, session 24.
    crossfade_hops: bool = True

    @property
    def data_delay_frames(self) -> int:
        """Frames a pose waits for data after its own frame's insole samples: the hop's newer frames (a window
        runs once its last arrives) plus the lookahead; at 30 Hz the default 5 + 5 is 9 frames, 300 ms."""
        return self.hop_frames - 1 + self.lookahead_frames

    def __post_init__(self) -> None:
        _check(1 <= self.steps <= 1000, "model.steps", self.steps, "1..1000")
        _check(self.cold_start_past_frames >= 0, "model.cold_start_past_frames", self.cold_start_past_frames, ">= 0")
        _check(self.min_stream_frames >= 1, "model.min_stream_frames", self.min_stream_frames, ">= 1")
        _check(-1.0 <= self.cold_start_min_corr <= 1.0, "model.cold_start_min_corr", self.cold_start_min_corr,
               "-1..1")  # fmt: skip
        _check(self.hop_frames >= 1, "model.hop_frames", self.hop_frames, ">= 1")
        _check(self.lookahead_frames >= 0, "model.lookahead_frames", self.lookahead_frames, ">= 0")
        _check(1 <= self.threads <= 64, "model.threads", self.threads, "1..64")
        _check(self.precision in ("float", "int8"), "model.precision", self.precision, '"float" or "int8"')
        _check(self.mirror_pose in ("auto", "on", "off"), "model.mirror_pose", self.mirror_pose,
               '"auto", "on" or "off"')  # fmt: skip


@dataclass(frozen=True)
class OscConfig:
    """OSC output of the creative /loco/... namespace."""

    host: str = ""  # empty = no OSC output
    port: int = 9000
    telemetry: bool = False  # per-foot /loco/foot/... telemetry
    pose: bool = True  # /loco/... pose messages (joints, root, contact, gait), edge/sinks/osc_pose_sink.py
    joints_packed: bool = True  # ... /loco/joints 66f
    joints_named: bool = False  # ... /loco/joint/<name> fff (22 messages)
    rotations: bool = True  # ... /loco/rotations 88f (global joint quaternions vs the T-pose)
    status: bool = True  # /loco/status/... heartbeat every run.status_period_s (edge/status.py)

    def __post_init__(self) -> None:
        _check(0 < self.port < 65536, "osc.port", self.port, "a UDP port 1..65535")
        _check_host("osc.host", self.host)


@dataclass(frozen=True)
class GaitConfig:
    """Cadence / phase / speed tracking from contacts and root velocity (edge/gait.py), and the run's gait
    report from the insoles' samples (edge/gait_report.py)."""

    window_steps: int = 4  # cadence = mean over the last N contact onsets (both feet)
    max_step_s: float = 2.0  # no onset for this long: cadence 0 and phases held (standing)
    speed_tau_s: float = 0.5  # low-pass time constant of the horizontal root speed
    # The gait report's contact: on above contact_on_n, off below contact_off_n (once loaded past it), a change
    # confirmed after min_phase_s (stamped at its start). Chosen on the three real OpenGo walks against the
    # Moticon gait report's own step events (README "Gait report").
    contact_on_n: float = 50.0
    contact_off_n: float = 120.0
    min_phase_s: float = 0.06
    min_stride_s: float = 0.4  # a shorter heel strike to heel strike is no stride (a stumble, a double tap)
    steady_tolerance: float = 0.2  # the summary's strides: within this share of the foot's median stride time

    def __post_init__(self) -> None:
        _check(1 <= self.window_steps <= 64, "gait.window_steps", self.window_steps, "1..64")
        _check(self.max_step_s > 0.0, "gait.max_step_s", self.max_step_s, "> 0")
        _check(self.speed_tau_s >= 0.0, "gait.speed_tau_s", self.speed_tau_s, ">= 0 (0 = unfiltered)")
        _check(0.0 < self.contact_on_n <= 5000.0, "gait.contact_on_n", self.contact_on_n, "0..5000 N")
        _check(0.0 < self.contact_off_n <= 5000.0, "gait.contact_off_n", self.contact_off_n, "0..5000 N")
        _check(0.0 <= self.min_phase_s <= 0.5, "gait.min_phase_s", self.min_phase_s, "0..0.5 s")
        _check(0.0 < self.min_stride_s < 2.0 * self.max_step_s, "gait.min_stride_s", self.min_stride_s,
               "0..2 * gait.max_step_s s")  # fmt: skip
        _check(0.0 < self.steady_tolerance <= 10.0, "gait.steady_tolerance", self.steady_tolerance, "0..10")


@dataclass(frozen=True)
class VrchatConfig:
    """VRChat OSC trackers (edge/sinks/osc_vrchat_sink.py); trackers 1 hip, 2/3 feet always."""

    host: str = ""  # empty = no VRChat output; a standalone Quest/Pico takes the headset's IP
    port: int = 9000
    knees: bool = False  # trackers 4/5 (upper legs, at the knees)
    chest: bool = False  # tracker 6 (upper chest)
    elbows: bool = False  # trackers 7/8 (upper arms, at the elbows): arms are guessed from insoles
    head_position: bool = True  # /tracking/trackers/head/position: aligns the OSC space to the avatar head
    head_yaw: bool = True  # /tracking/trackers/head/rotation (0, yaw, 0): aligns heading
    user_height_m: float = 0.0  # the user's real height; 0 = positions 1:1 (no scaling)

    def __post_init__(self) -> None:
        _check(0 < self.port < 65536, "vrchat.port", self.port, "a UDP port 1..65535")
        _check_host("vrchat.host", self.host)
        h = self.user_height_m
        _check(h == 0.0 or 0.5 <= h <= 2.5, "vrchat.user_height_m", h, "0 (no scaling) or 0.5..2.5 m")


@dataclass(frozen=True)
class VmcConfig:
    """VMC protocol Performer output to a Marionette (edge/sinks/osc_vmc_sink.py)."""

    host: str = ""  # empty = no VMC output
    port: int = 39539
    locomotion: bool = True  # Hips carry the horizontal trajectory; false = walk in place
    upper_chest: bool = True  # send UpperChest; false folds it into Chest (avatars without UpperChest)
    avatar_height_m: float = 0.0  # receiving avatar's height, scales Hips/offsets; 0 = 1:1

    def __post_init__(self) -> None:
        _check(0 < self.port < 65536, "vmc.port", self.port, "a UDP port 1..65535")
        _check_host("vmc.host", self.host)
        h = self.avatar_height_m
        _check(h == 0.0 or 0.3 <= h <= 5.0, "vmc.avatar_height_m", h, "0 (no scaling) or 0.3..5 m")


@dataclass(frozen=True)
class RecordConfig:
    """Session recording: BVH + PNG summary (edge/sinks/bvh_sink.py)."""

    dir: str = ""  # empty = no recording
    flush_period_s: float = 1.0  # frames are written and fsynced this often (what a kill -9 can lose)
    rest_fit_s: float = 1.0  # the BVH rest pose (bone lengths) is fitted on the first frames of this span
    summary_png: bool = True  # write <take>.png (trajectory, contacts, joint curves) on close
    autostart: bool = True  # record from the start; false: wait for /loco/control/record/start

    def __post_init__(self) -> None:
        _check(0.05 <= self.flush_period_s <= 60.0, "record.flush_period_s", self.flush_period_s, "0.05..60")
        _check(0.0 < self.rest_fit_s <= 60.0, "record.rest_fit_s", self.rest_fit_s, "0 < s <= 60")


@dataclass(frozen=True)
class FootLockConfig:
    """Pressure-contact foot pinning with two-bone leg IK (edge/foot_lock.py)."""

    enabled: bool = True
    blend_out_s: float = 0.2  # after toe-off the pin fades out over this time
    follow_tau_s: float = 1.0  # the pin creeps toward the prediction with this time constant (0 = rigid)
    max_correction_m: float = 0.3  # a pin further than this from the prediction is dragged along
    heel_lift_m: float = 0.03  # ankle rise (vs the toe, since contact) over which the pivot moves to the toe
    # Fraction of a stance foot's horizontal correction that moves the whole body. 0: the root is the
    # displacement regressor's alone; the lock's foot odometry (the model's stride) lost 23-45 % of the
    # distance on the real walks and bent their steps (docs/results/ablation.md).
    body_share: float = 0.0
    # Zero-velocity stance: a loaded foot whose gyro has read below still_gyro_dps for still_settle_s is not
    # moving, whatever the model draws (real quiet standing reads 0.01-1.5 deg/s, a walking foot rolls
    # through stance at tens of deg/s): its pins then stop following the prediction and the heel stays down.
    still_gyro_dps: float = 10.0  # 0 turns the gate off
    still_settle_s: float = 0.1
    # After contact onset the pins follow the prediction this long: the smoothed foot arrives a few cm after
    # the insole's contact edge; pinning at the edge planted it short (+8 % cadence on a real walk at 0 s).
    settle_s: float = 0.1

    def __post_init__(self) -> None:
        _check(0.0 <= self.blend_out_s <= 2.0, "foot_lock.blend_out_s", self.blend_out_s, "0..2 s")
        _check(self.follow_tau_s >= 0.0, "foot_lock.follow_tau_s", self.follow_tau_s, ">= 0")
        corr_m = self.max_correction_m
        _check(0.0 < corr_m <= 1.0, "foot_lock.max_correction_m", corr_m, "0..1 m")
        _check(0.0 < self.heel_lift_m <= 0.2, "foot_lock.heel_lift_m", self.heel_lift_m, "0..0.2 m")
        _check(0.0 <= self.body_share <= 1.0, "foot_lock.body_share", self.body_share, "0..1")
        _check(0.0 <= self.still_gyro_dps <= 100.0, "foot_lock.still_gyro_dps", self.still_gyro_dps, "0..100 deg/s")
        _check(0.0 <= self.still_settle_s <= 5.0, "foot_lock.still_settle_s", self.still_settle_s, "0..5 s")
        _check(0.0 <= self.settle_s <= 1.0, "foot_lock.settle_s", self.settle_s, "0..1 s")


@dataclass(frozen=True)
class SmoothingConfig:
    """One Euro smoothing of the model's root-relative joints before the foot lock (edge/pose_filter.py).

    Per joint the cutoff is ``min_cutoff_hz + beta_hz_per_m_s * speed``: slow joints are smoothed hard
    (jitter), fast ones follow with little lag (a swinging foot).
    """

    enabled: bool = True
    # Chosen on the validation split with the shipped model (docs/results/ablation.md): beta 1 beat 3 and 10
    # on MPJPE_legs, MPJVE_legs and jitter alike. min_cutoff: 2 Hz until the mirror average (session 21) took
    # the raw jitter down by a sixth; then 2 / 6 / 8 / 12 Hz on validation read MPJPE_legs 5.16 / 4.69 / 4.61 /
    # 4.55 cm and jitter 284 / 303 / 311 / 323 m/s^3 through the whole chain. 8 Hz is the lowest-error cutoff
    # whose jitter stays below what the chain gave before the mirror average (332 on validation, 413 on the
    # first 24 test takes, where 8 Hz reads 409). Session 24's hop cross-fade took the raw jitter down again
    # (validation 370 -> 331): 8 / 12 / 16 / 24 / 32 Hz then read MPJPE_legs 4.63 / 4.57 / 4.55 / 4.54 / 4.54 cm,
    # MPJVE_legs 31.8 / 31.1 / 30.8 / 30.7 / 30.7 cm/s and jitter 287 / 296 / 303 / 312 / 318 m/s^3 through the
    # whole chain; past 16 Hz the error stops falling while the jitter keeps rising, and 16 Hz keeps the jitter
    # below the 311 the chain gave before the cross-fade (first 24 test takes: 355, was 388).
    min_cutoff_hz: float = 16.0
    beta_hz_per_m_s: float = 1.0
    d_cutoff_hz: float = 5.0  # low-pass of the speed estimate that drives the cutoff

    def __post_init__(self) -> None:
        _check(0.05 <= self.min_cutoff_hz <= 50.0, "smoothing.min_cutoff_hz", self.min_cutoff_hz, "0.05..50 Hz")
        _check(0.0 <= self.beta_hz_per_m_s <= 100.0, "smoothing.beta_hz_per_m_s", self.beta_hz_per_m_s,
               "0..100 Hz per m/s")  # fmt: skip
        _check(0.05 <= self.d_cutoff_hz <= 50.0, "smoothing.d_cutoff_hz", self.d_cutoff_hz, "0.05..50 Hz")


@dataclass(frozen=True)
class ControlConfig:
    """OSC control input (calibrate, record start/stop; edge/control.py). Off unless ``enabled``."""

    enabled: bool = False
    bind: str = "127.0.0.1"  # IP address of the interface to listen on (an address, never a name to resolve)
    port: int = 9001
    allow: list[str] = field(default_factory=lambda: ["127.0.0.1"])  # sender IPs / CIDR networks accepted
    max_commands_per_s: float = 5.0  # a flood beyond this is dropped (counted)

    def __post_init__(self) -> None:
        _check(0 < self.port < 65536, "control.port", self.port, "a UDP port 1..65535")
        try:
            ipaddress.ip_address(self.bind)
        except ValueError:
            _check(
                False, "control.bind", self.bind, "an IP address of this machine's interface, e.g. 127.0.0.1"
            )
        for item in self.allow:
            try:
                ipaddress.ip_network(item, strict=False)
            except (ValueError, TypeError):
                _check(False, "control.allow", item, "IP addresses or networks such as 192.168.4.0/24")
        rate = self.max_commands_per_s
        _check(0.0 < rate <= 100.0, "control.max_commands_per_s", rate, "0 < rate <= 100")


@dataclass(frozen=True)
class I2cConfig:
    """Optional I2C devices on the Pi (edge/i2c/) and the pelvis-IMU heading fusion (edge/heading_fusion)."""

    # auto: use what is found; on: as auto, but absence is a warning; off: never open the bus.
    enabled: Literal["auto", "on", "off"] = "auto"
    bus: int = 1  # /dev/i2c-<bus>; 1 = the Pi header's GPIO2/GPIO3
    pelvis_imu: Literal["auto", "bno055", "none"] = "auto"  # auto: also probe the other BNO055 address
    pelvis_address: int = 0x28  # BNO055 0x28 (ADR low) or 0x29
    pelvis_mode: Literal["ndof", "imu"] = "ndof"  # ndof: + magnetometer, absolute heading; imu: drifts slowly
    pelvis_placement: str = "P1"  # BNO055 mounting P0..P7 (datasheet 3.4): the chip's remapped Z must be up
    pelvis_poll_hz: float = 50.0  # orientation reads per second (the chip fuses at 100 Hz)
    battery: Literal["auto", "max17048", "none"] = "auto"  # gauge at 0x36; answers only with a cell attached
    battery_poll_s: float = 5.0  # one battery read per this many seconds
    retry_s: float = 1.0  # after 3 errors in a row: re-initialise after this long (doubling up to 30 s)
    error_log_period_s: float = 30.0  # at most one error log line per device per this period
    heading_fusion: bool = True  # correct the root heading drift with the pelvis IMU (when one is present)
    heading_tau_s: float = 30.0  # complementary-filter time constant: far slower than gait's ~1 Hz swing
    heading_capture_s: float = 2.0  # mount offset = mean IMU-vs-pose heading difference over the first N s
    heading_stale_s: float = 0.5  # no IMU reading this recent: correction frozen, frames flagged stale
    heading_max_step_deg: float = 30.0  # innovation clamp: one outlier moves the estimate <= this * dt / tau
    heading_pose_lag_s: float = 0.167  # frame -> read time when no per-frame read times are given (lookahead)
    heading_min_calib_sys: int = 0  # ignore readings below this BNO055 system calibration level (0..3)

    def __post_init__(self) -> None:
        _check(self.enabled in ("auto", "on", "off"), "i2c.enabled", self.enabled, '"auto", "on" or "off"')
        _check(0 <= self.bus <= 255, "i2c.bus", self.bus, "a bus number 0..255 (/dev/i2c-N)")
        _check(self.pelvis_imu in ("auto", "bno055", "none"), "i2c.pelvis_imu", self.pelvis_imu,
               '"auto", "bno055" or "none"')  # fmt: skip
        addr = self.pelvis_address
        _check(addr in (0x28, 0x29), "i2c.pelvis_address", addr, "0x28 or 0x29 (40 or 41)")
        _check(self.pelvis_mode in ("ndof", "imu"), "i2c.pelvis_mode", self.pelvis_mode, '"ndof" or "imu"')
        placements = ", ".join(f"P{i}" for i in range(8))  # BNO055 datasheet 3.4 (edge/i2c/bno055.py)
        _check(
            self.pelvis_placement in placements.split(", "),
            "i2c.pelvis_placement",
            self.pelvis_placement,
            placements,
        )
        rate_hz = self.pelvis_poll_hz
        _check(0.0 < rate_hz <= 200.0, "i2c.pelvis_poll_hz", rate_hz, "0 < rate <= 200")
        _check(self.battery in ("auto", "max17048", "none"), "i2c.battery", self.battery,
               '"auto", "max17048" or "none"')  # fmt: skip
        _check(0.1 <= self.battery_poll_s <= 3600.0, "i2c.battery_poll_s", self.battery_poll_s, "0.1..3600 s")
        _check(0.0 < self.retry_s <= 60.0, "i2c.retry_s", self.retry_s, "0 < s <= 60")
        _check(self.error_log_period_s >= 0.0, "i2c.error_log_period_s", self.error_log_period_s, ">= 0")
        tau_s = self.heading_tau_s
        _check(1.0 <= tau_s <= 3600.0, "i2c.heading_tau_s", tau_s, "1..3600 s (tens of seconds: above gait)")
        capture_s = self.heading_capture_s
        _check(0.0 <= capture_s <= 60.0, "i2c.heading_capture_s", capture_s, "0..60 s")
        _check(0.0 < self.heading_stale_s <= 10.0, "i2c.heading_stale_s", self.heading_stale_s, "0 < s <= 10")
        step = self.heading_max_step_deg
        _check(0.0 < step <= 180.0, "i2c.heading_max_step_deg", step, "0 < deg <= 180")
        lag = self.heading_pose_lag_s
        _check(0.0 <= lag <= 5.0, "i2c.heading_pose_lag_s", lag, "0..5 s")
        calib = self.heading_min_calib_sys
        _check(calib in (0, 1, 2, 3), "i2c.heading_min_calib_sys", calib, "a calibration level 0..3")


_LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")


@dataclass(frozen=True)
class RunConfig:
    """Run-level settings."""

    duration_s: float = 0.0  # stop after this many seconds of data; 0 = until the source ends
    status_period_s: float = 1.0  # one status line on stderr at most this often
    idle_exit_s: float = (
        0.0  # end the run when a live source delivered nothing for this long (wall s); 0 = never
    )
    open_retry_s: float = (
        0.0  # a source that cannot be opened is retried every 1 s for this long; -1 = forever
    )
    log_level: str = "INFO"  # DEBUG, INFO, WARNING, ERROR or CRITICAL

    def __post_init__(self) -> None:
        _check(self.duration_s >= 0.0, "run.duration_s", self.duration_s, ">= 0 (0 = until the source ends)")
        _check(self.status_period_s > 0.0, "run.status_period_s", self.status_period_s, "> 0")
        _check(self.idle_exit_s >= 0.0, "run.idle_exit_s", self.idle_exit_s, ">= 0 (0 = never)")
        _check(self.open_retry_s >= 0.0 or self.open_retry_s == -1.0, "run.open_retry_s", self.open_retry_s,
               ">= 0, or -1 for forever")  # fmt: skip
        _check(self.log_level.upper() in _LOG_LEVELS, "run.log_level", self.log_level, " / ".join(_LOG_LEVELS))


@dataclass(frozen=True)
class EdgeConfig:
    """The whole runtime configuration."""

    source: SourceConfig = field(default_factory=SourceConfig)
    serial: SerialConfig = field(default_factory=SerialConfig)
    orientation: OrientationConfig = field(default_factory=OrientationConfig)
    window: WindowConfig = field(default_factory=WindowConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    osc: OscConfig = field(default_factory=OscConfig)
    gait: GaitConfig = field(default_factory=GaitConfig)
    vrchat: VrchatConfig = field(default_factory=VrchatConfig)
    vmc: VmcConfig = field(default_factory=VmcConfig)
    record: RecordConfig = field(default_factory=RecordConfig)
    smoothing: SmoothingConfig = field(default_factory=SmoothingConfig)
    foot_lock: FootLockConfig = field(default_factory=FootLockConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    i2c: I2cConfig = field(default_factory=I2cConfig)
    run: RunConfig = field(default_factory=RunConfig)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _check(ok: bool, key: str, value: object, expected: str) -> None:
    if not ok:
        raise ConfigError(f"config {key} = {value!r}: expected {expected}")


def _check_host(key: str, host: str) -> None:
    """An output destination: "" (off), a host name or an IP address; its port is a key of its own, so
    "HOST:PORT", "[IPv6]" or a stray space is an error here (the sender would never resolve it: no output)."""
    if not host:
        return
    try:
        ipaddress.ip_address(host)
        return
    except ValueError:
        pass
    ok = not any(c.isspace() or c in ":[]/" for c in host)
    _check(ok, key, host, f"a host name or IP address without a port (that is {key.replace('host', 'port')}; "
           "IPv6 without brackets)")  # fmt: skip


def _coerce(key: str, value: Any, annotation: Any, origin: str) -> Any:
    """Check one value against a field type; ints are accepted for floats, nothing else is converted. Floats
    must be finite (nan / inf is never a setting: checks such as ``x > 0`` would let nan through), a bool is
    no int (TOML ``port = true``), and list items are checked against the list's item type."""
    target = annotation if isinstance(annotation, type) else typing.get_origin(annotation) or annotation
    if isinstance(annotation, types.UnionType):
        target = tuple(a for a in annotation.__args__ if isinstance(a, type))
    if target is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if target is bool and not isinstance(value, bool):
        raise ConfigError(f"{origin}: {key} = {value!r}: expected true or false")
    if target is int and isinstance(value, bool):
        raise ConfigError(f"{origin}: {key} = {value!r}: expected an integer")
    if isinstance(target, (type, tuple)) and not isinstance(value, target):
        name = getattr(target, "__name__", str(target))
        raise ConfigError(f"{origin}: {key} = {value!r}: expected a {name}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{origin}: {key} = {value!r}: expected a finite number")
    if target in (list, tuple) and typing.get_args(annotation):
        item = typing.get_args(annotation)[0]
        return type(value)(_coerce(f"{key}[{k}]", v, item, origin) for k, v in enumerate(value))
    return value


def _apply(section_obj: Any, section: str, values: dict[str, Any], origin: str) -> Any:
    hints = typing.get_type_hints(type(section_obj))
    known = {f.name for f in dataclasses.fields(section_obj)}
    changes = {}
    for key, value in values.items():
        if key not in known:
            raise ConfigError(f"{origin}: unknown key {section}.{key} (known: {', '.join(sorted(known))})")
        changes[key] = _coerce(f"{section}.{key}", value, hints[key], origin)
    try:
        return dataclasses.replace(section_obj, **changes)
    except ConfigError as e:
        raise ConfigError(f"{origin}: {e}") from e


def merge(cfg: EdgeConfig, overrides: dict[str, Any], origin: str) -> EdgeConfig:
    """Apply a nested ``{section: {key: value}}`` mapping; unknown sections/keys raise ConfigError."""
    sections = {f.name for f in dataclasses.fields(cfg)}
    changes = {}
    for section, values in overrides.items():
        if section in sections and not isinstance(values, dict):
            raise ConfigError(f"{origin}: [{section}] is a section: expected a [{section}] table of keys, "
                              f"not {section} = {values!r}")  # fmt: skip
        if section not in sections and not isinstance(values, dict):
            raise ConfigError(f"{origin}: key {section} = {values!r} is outside any [section] "
                              f"(sections: {', '.join(sorted(sections))})")  # fmt: skip
        if section not in sections:
            raise ConfigError(f"{origin}: unknown section [{section}] (known: {', '.join(sorted(sections))})")
        changes[section] = _apply(getattr(cfg, section), section, values, origin)
    return dataclasses.replace(cfg, **changes)


def read_toml(path: str | Path) -> tuple[str, dict[str, Any]]:
    """The text and table of the TOML file ``path`` (a UTF-8 BOM, as Windows editors write, is dropped).

    Raises:
        ConfigError: the file cannot be read, is not UTF-8 (names the line) or is not TOML (line and column).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except OSError as e:
        raise ConfigError(f"cannot read config file {p}: {e.strerror or e}") from e
    except UnicodeDecodeError as e:
        line = p.read_bytes()[: e.start].count(b"\n") + 1
        utf16 = " (it is UTF-16)" if e.object[:2] in (b"\xff\xfe", b"\xfe\xff") else ""
        raise ConfigError(f"config file {p}:{line}: not UTF-8 (byte 0x{e.object[e.start]:02x}){utf16}; TOML "
                          "files are UTF-8: save it as UTF-8") from e  # fmt: skip
    try:
        return text, tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config file {p}: {e}") from e


_KEY_REF = re.compile(r"unknown section \[([\w.]+)\]|\[(\w+)\] is a section|key (\w+) = .* is outside any"
                      r"|(?<![\w.])(\w+)\.(\w+)")  # fmt: skip


def toml_line(text: str, message: str) -> int | None:
    """The line of the TOML ``text`` that a config error ``message`` is about: of the first ``section.key``
    it names that the file sets (in a ``[section]`` table, as a dotted ``section.key`` or, for a top-level
    key, at the top), else of the first such section's ``[section]`` header or ``section = ...`` line; None
    when the file holds none of them (the value came from elsewhere). Shared by edge-run and s2m-train."""
    refs: list[tuple[str | None, str | None]] = []  # (section, key); section None: a top-level key
    for m in _KEY_REF.finditer(message):
        if m[1] or m[2]:
            refs.append((m[1] or m[2], None))
        elif m[3]:
            refs.append((None, m[3]))
        else:
            refs.append((m[4], m[5]))
    lines = text.splitlines()

    def find(section: str | None, key: str | None) -> int | None:
        current: str | None = None
        for no, line in enumerate(lines, 1):
            if h := re.match(r"\s*\[\s*([\w.\"]+)\s*\]", line):
                current = h[1].replace('"', "")
                if key is None and current == section:
                    return no
                if key is not None and current == f"{section}.{key}":  # [window.sub]: a key that is a table
                    return no
                continue
            assign = re.match(r"\s*([\w.\"]+?)\s*=", line)
            name = assign[1].replace('"', "").replace(" ", "") if assign else None
            if name is None:
                continue
            if section is None and current is None and name == key:
                return no
            if key is None and current is None and name.split(".")[0] == section:  # window = 5, window.k = 1
                return no
            if key is not None and (current == section and name.split(".")[0] == key
                                    or current is None and name == f"{section}.{key}"):  # fmt: skip
                return no
        return None

    for section, key in refs:
        if key is not None and (line := find(section, key)) is not None:
            return line
    for section, key in refs:
        if section is not None and (line := find(section, None)) is not None:
            return line
    return None


def _at_line(error: ConfigError, text: str, origin: str) -> ConfigError:
    """``error`` with the line it is about appended, as tomllib words its own: "... (at line N)"."""
    line = toml_line(text, str(error).removeprefix(f"{origin}: "))
    return ConfigError(f"{error} (at line {line})") if line is not None else error


def load_config(path: str | Path | None = None, overrides: list[str] | None = None) -> EdgeConfig:
    """Defaults, then the TOML file at ``path`` (if given), then ``section.key=value`` overrides.

    Raises:
        ConfigError: unreadable file, TOML syntax error (with line), unknown key, wrong type or range (with
            the line that sets it).
    """
    cfg = EdgeConfig()
    autostart_origin = ""  # where record.autostart was last set (checked with control.enabled at the end)
    text = ""
    if path is not None:
        p = Path(path)
        text, data = read_toml(p)
        try:
            cfg = merge(cfg, data, str(p))
        except ConfigError as e:
            raise _at_line(e, text, str(p)) from e
        autostart_origin = str(p) if "autostart" in (data.get("record") or {}) else autostart_origin
    for item in overrides or []:
        section, name, value = parse_override(item)
        cfg = merge(cfg, {section: {name: _as_field_str(cfg, section, name, value, item)}}, f"override {item!r}")
        if (section, name) == ("record", "autostart"):
            autostart_origin = f"override {item!r}"
    if not cfg.record.autostart and not cfg.control.enabled:  # the take waits for a command nothing can send
        error = ConfigError(f"{autostart_origin}: config record.autostart = False: waits for "
                            "/loco/control/record/start, but control.enabled is false: nothing would ever be "
                            "recorded (expected control.enabled = true, or record.autostart = true)")  # fmt: skip
        raise _at_line(error, text, autostart_origin) if autostart_origin == str(path) else error
    return cfg


def _as_field_str(cfg: EdgeConfig, section: str, name: str, value: Any, item: str) -> Any:
    """A command-line value for a str field as its text: ``record.dir=2024`` means the folder "2024", not 2024."""
    fields = {f.name: f for f in dataclasses.fields(cfg)}
    if section in fields and name in {f.name for f in dataclasses.fields(getattr(cfg, section))}:
        hint = typing.get_type_hints(type(getattr(cfg, section)))[name]
        if hint is str and not isinstance(value, str):
            return item.partition("=")[2].strip()
    return value


def parse_override(item: str) -> tuple[str, str, Any]:
    """``section.key=value`` -> (section, key, TOML value); a bare word is taken as a string.

    Raises:
        ConfigError: no ``=`` or no ``section.`` prefix.
    """
    key, sep, raw = item.partition("=")
    section, dot, name = key.strip().partition(".")
    if not sep or not dot:
        raise ConfigError(f"override {item!r}: expected section.key=value, e.g. window.rate_hz=30")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # bare strings need no quotes on the command line
    return section.strip(), name.strip(), value
