"""A synthetic straight walk on the canonical skeleton, with exactly planted stance feet (ground truth), and a
"model output" version of it with foot sliding and jitter. Runtime world frame (X fwd, Y left, Z up), m.

Kinematics: hips move forward at ``speed`` with a small vertical bob; each foot is flat on the floor for the
first 60 % of its stride (left heel strike at phase 0, right at 0.5) and swings forward on a raised arc for the
rest; knees come from a two-bone IK with the default rest lengths, bending forward; the upper body is the rest
pose with the arms hanging and swinging. Bone lengths are constant, so FK from the T-pose is exact.
"""

from __future__ import annotations

import numpy as np

from edge.foot_lock import two_bone_ik
from edge.kinematics import RestPose, canonical_to_runtime
from edge.pose import PoseFrame
from edge.skeleton import JOINT_INDEX as J

STANCE = 0.6
STRIDE_S = 1.1


def _foot(phase: np.ndarray, stride_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ankle x offset (from the stride's footfall), ankle lift and contact for stride phases in [0, 1)."""
    swing = np.clip((phase - STANCE) / (1.0 - STANCE), 0.0, 1.0)
    x = stride_m * 0.5 * (1.0 - np.cos(np.pi * swing))
    lift = 0.07 * np.sin(np.pi * swing)
    return x, lift, phase < STANCE


def ground_truth(n_frames: int = 330, rate_hz: float = 30.0, speed: float = 0.9) -> list[PoseFrame]:
    """Ground-truth frames of the walk."""
    rest = RestPose.default()
    off = canonical_to_runtime(rest.offsets_c)
    t = np.arange(n_frames) / rate_hz
    stride_m = speed * STRIDE_S
    ankle_z = -off[J["LeftToeBase"], 2]  # toes on the floor, foot flat
    frames = []
    for i, ti in enumerate(t):
        p = np.zeros((22, 3))
        p[J["Hips"]] = [speed * ti, 0.0, 0.84 + 0.012 * np.cos(4 * np.pi * ti / STRIDE_S)]
        contact = np.zeros(2, bool)
        for side, (name, shift) in enumerate((("Left", 0.0), ("Right", 0.5))):
            cycles = ti / STRIDE_S + shift
            phase, k = cycles % 1.0, np.floor(cycles)
            x, lift, on = _foot(np.array(phase), stride_m)
            hip = p[0] + off[J[f"{name}UpLeg"]]
            ankle = np.array(
                [stride_m * (k + 0.3) - shift * stride_m + x, hip[1] + 0.01 * (1 - 2 * side), ankle_z + lift]
            )
            knee_guess = (hip + ankle) / 2 + [0.05, 0.0, 0.0]
            lengths = np.linalg.norm(off[[J[f"{name}Leg"], J[f"{name}Foot"]]], axis=1)
            knee_seed = hip + (knee_guess - hip) / np.linalg.norm(knee_guess - hip) * lengths[0]
            ankle_seed = knee_seed + (ankle - knee_seed) / np.linalg.norm(ankle - knee_seed) * lengths[1]
            knee, ankle = two_bone_ik(hip, knee_seed, ankle_seed, ankle)
            pitch = -0.5 * np.sin(np.pi * np.clip((phase - STANCE) / (1 - STANCE), 0, 1))
            toe_off = off[J[f"{name}ToeBase"]]
            c, s = np.cos(pitch), np.sin(pitch)
            toe = ankle + [c * toe_off[0] - s * toe_off[2], toe_off[1], s * toe_off[0] + c * toe_off[2]]
            p[[J[f"{name}UpLeg"], J[f"{name}Leg"], J[f"{name}Foot"], J[f"{name}ToeBase"]]] = [
                hip,
                knee,
                ankle,
                toe,
            ]
            contact[side] = bool(on)
        for name in ("Spine", "Spine1", "Spine3", "Neck", "Head", "LeftShoulder", "RightShoulder"):
            parent = {"Spine": "Hips", "Spine1": "Spine", "Spine3": "Spine1", "Neck": "Spine3", "Head": "Neck",
                      "LeftShoulder": "Spine3", "RightShoulder": "Spine3"}[name]  # fmt: skip
            p[J[name]] = p[J[parent]] + off[J[name]]
        for side, name in enumerate(("Left", "Right")):
            swing = 0.3 * np.sin(2 * np.pi * ti / STRIDE_S) * (1 if side else -1)
            down = np.array([np.sin(swing), 0.0, -np.cos(swing)])
            p[J[f"{name}Arm"]] = p[J[f"{name}Shoulder"]] + off[J[f"{name}Arm"]]
            p[J[f"{name}ForeArm"]] = p[J[f"{name}Arm"]] + down * np.linalg.norm(off[J[f"{name}ForeArm"]])
            p[J[f"{name}Hand"]] = p[J[f"{name}ForeArm"]] + down * np.linalg.norm(off[J[f"{name}Hand"]])
        vel = np.array([speed, 0.0, 0.0], np.float32)
        frames.append(PoseFrame(i, float(ti), p.astype(np.float32), vel, contact))
    return frames


def with_model_error(frames: list[PoseFrame], slide_m_s: float = 0.25, jitter_m: float = 0.006,
                     seed: int = 0) -> list[PoseFrame]:  # fmt: skip
    """The walk as a model might predict it: every joint jittered (gaussian, ``jitter_m`` per axis), and each
    stance foot (ankle + toe) sliding at ``slide_m_s`` in a random horizontal direction from its onset."""
    rng = np.random.default_rng(seed)
    out, drift, direction, prev = [], np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(2, bool)
    dt = frames[1].t_s - frames[0].t_s
    for f in frames:
        j = f.joints_m.astype(np.float64) + rng.normal(scale=jitter_m, size=(22, 3))
        for side, name in enumerate(("Left", "Right")):
            if f.contact[side] and not prev[side]:
                a = rng.uniform(0, 2 * np.pi)
                direction[side], drift[side] = [np.cos(a), np.sin(a), 0.0], 0.0
            if f.contact[side]:
                drift[side] += direction[side] * slide_m_s * dt
            else:  # the predicted swing foot converges back onto the true one
                drift[side] *= 0.8
            j[[J[f"{name}Foot"], J[f"{name}ToeBase"]]] += drift[side]
        prev = f.contact.copy()
        out.append(PoseFrame(f.index, f.t_s, j.astype(np.float32), f.root_velocity_m_s, f.contact))
    return out
