"""Creative ``/loco/...`` pose namespace for TouchDesigner / Max / Isadora: float32 arguments only.

Runtime world frame (X forward, Y left, Z up, metres; joint order :data:`edge.skeleton.JOINT_NAMES`). One
bundle per frame (split at 1472 bytes when ``osc.joints_named`` adds 22 messages); ``[osc]`` keys in brackets::

    /loco/pose/frame f        output frame number             /loco/pose/time f  device time, s
    /loco/pose/degraded f     1 while an insole is stale
    /loco/joints 66f          22 x (x, y, z), m               [joints_packed]
    /loco/joint/<Name> fff    one per joint, e.g. /loco/joint/LeftFoot   [joints_named]
    /loco/rotations 88f       22 x (w, x, y, z) global joint rotation vs the T-pose   [rotations]
    /loco/root/pos fff        Hips, m                         /loco/root/yaw f  heading, deg CCW from +X
    /loco/root/velocity fff   m/s                             /loco/contact ff  left, right (0/1)
    /loco/gait/cadence f      steps/min                       /loco/gait/phase ff  left, right in [0, 1)
    /loco/gait/speed f        horizontal root speed, m/s (low-passed)
    /loco/gait/stride ff      left, right: length of each foot's last stride from its odometry, m (0 = none yet)

The address prefix differs from the telemetry sink's ``/loco/frame i`` and ``/loco/foot/...``, so both may go
to one port.
"""

from __future__ import annotations

import logging

import numpy as np

from edge.config import GaitConfig, OscConfig
from edge.gait import GaitTracker
from edge.kinematics import PoseSolver, canonical_to_runtime
from edge.pose import PoseFrame
from edge.rotations import quat_from_matrix
from edge.sinks.osc_packing import BundledOscSink
from edge.sinks.osc_transport import OscMessage, OscSender, floats
from edge.skeleton import JOINT_NAMES

log = logging.getLogger(__name__)


def runtime_quats(global_rot_c: np.ndarray) -> np.ndarray:
    """(22, 4) (w, x, y, z) runtime-frame quaternions of (22, 3, 3) canonical-frame rotations.

    The frames differ by a proper rotation P (canonical = P runtime), so only the axis moves: ``P^T axis``.
    """
    q = quat_from_matrix(global_rot_c)
    return np.concatenate([q[:, :1], canonical_to_runtime(q[:, 1:])], axis=1)


class LocoPoseSink(BundledOscSink):
    """Sends the ``/loco/...`` pose bundle to ``osc.host:osc.port``.

    Args:
        osc: the ``[osc]`` section (destination and which joint messages).
        gait: the ``[gait]`` section (cadence/phase/speed tracking).
        solver: a :class:`PoseSolver` shared with other sinks (only used when ``osc.rotations``).
    """

    def __init__(self, osc: OscConfig, gait: GaitConfig, solver: PoseSolver | None = None) -> None:
        self.cfg = osc
        self.gait = GaitTracker(gait)
        self.solver = solver if solver is not None else PoseSolver()
        self.sender = OscSender(osc.host, osc.port)
        self.skipped_frames = 0
        self.frames_sent = 0

    def messages(self, pose: PoseFrame) -> list[OscMessage] | None:
        """This frame's messages, or None (counted) when the pose has non-finite values."""
        joints = np.asarray(pose.joints_m, dtype=np.float64)
        velocity = np.asarray(pose.root_velocity_m_s, dtype=np.float64)
        if not (np.all(np.isfinite(joints)) and np.all(np.isfinite(velocity))):
            self.skipped_frames += 1
            return None
        contact = np.asarray(pose.contact, dtype=bool)
        state = self.gait.update(pose.t_s, contact, velocity, pose.foot_track)
        out = [
            floats("/loco/pose/frame", [pose.index]),
            floats("/loco/pose/time", [pose.t_s]),
            floats("/loco/pose/degraded", [float(pose.degraded)]),
        ]
        if self.cfg.joints_packed:
            out.append(floats("/loco/joints", joints.reshape(-1)))
        if self.cfg.joints_named:
            out += [floats(f"/loco/joint/{name}", joints[j]) for j, name in enumerate(JOINT_NAMES)]
        if self.cfg.rotations:
            solved = self.solver.solve(pose)
            if solved is not None:
                out.append(floats("/loco/rotations", runtime_quats(solved.global_rot_c).reshape(-1)))
        out += [
            floats("/loco/root/pos", joints[0]),
            floats("/loco/root/yaw", [np.rad2deg(pose.root_yaw_rad)]),
            floats("/loco/root/velocity", velocity),
            floats("/loco/contact", contact.astype(np.float64)),
            floats("/loco/gait/cadence", [state.cadence_spm]),
            floats("/loco/gait/phase", state.phase),
            floats("/loco/gait/speed", [state.speed_m_s]),
            floats("/loco/gait/stride", state.stride_m),
        ]
        return out
