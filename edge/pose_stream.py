"""Streaming pose reconstruction: one model window per hop, history inpainting, root trajectory (paper §3.4-3.5).

Every ``hop_frames`` new aligned frames the caller passes the newest :class:`~edge.window.InsoleWindow`
(W frames). With lookahead L, the newest pose emitted is for window frame ``W-1-L``: the frames after it are
future context only. The first ``H = W - L - n`` frames of the window (n = new frames since the last call)
were emitted before; they are given to the sampler as known clean history (inpainting, the model was trained
with such masks), so each call emits exactly the n newly finished frames and consecutive outputs join.

Root trajectory: the displacement regressor predicts each frame's root displacement in the runtime world
frame (its inputs are world-frame foot accelerations and foot-frame gyros, trained with random yaw), so the
displacements are summed as they are, with no rotation: the trajectory shares the world frame's yaw. Each
frame takes the displacement of the window it is emitted from. The trajectory starts at x = y = 0 with the
lowest joint of the first pose on the floor (z = 0). With an ``odometry`` config whose ``fusion`` is on, the
horizontal root then follows the stance feet's odometry on long time scales (:mod:`edge.root_fusion`).

Heading-canonical models (manifest ``canonical_heading``, :mod:`edge.model_frame`): each window's world
accelerations are turned by minus the window's mean foot heading (over its loaded frames with manifest
``heading_from_contact``) before the model, its joints and
displacements turned back after; the history is kept in the world frame and turned into each window's frame.

Determinism: the sampler starts every hop from the same fixed noise x_T (``model.noise_seed``), so a replay
gives bit-identical poses. Time comes from the windows' device times (STYLE R9); no clock is read here.
"""

from __future__ import annotations

import logging

import numpy as np

from edge.config import OdometryConfig
from edge.model import PoseModel
from edge.model_frame import foot_heading_rad, rotate_model_channels, rotate_z, window_heading_rad
from edge.pose import PoseFrame
from edge.root_fusion import RootFusion
from edge.skeleton import JOINT_INDEX
from edge.window import IX_CONTACT, SL_GYRO, SL_ODOMETRY, SL_QUAT, InsoleWindow

log = logging.getLogger(__name__)

_FOOT_JOINTS = [JOINT_INDEX[n] for n in ("LeftFoot", "LeftToeBase", "RightFoot", "RightToeBase")]


class StreamingPoseEstimator:
    """Stateful, Fusion-shaped: ``update(window) -> list[PoseFrame]`` once per hop, ``reset()`` to restart.

    Counters: ``windows_run`` (model passes), ``restarts`` (passes after the first that had no history: a
    gap longer than the window's history, or a device clock reset), ``clock_restarts`` (the restarts where
    window time went back: a clock reset, never a gap or windows the worker dropped while it caught up).
    """

    def __init__(self, model: PoseModel, odometry: OdometryConfig | None = None) -> None:
        self.model = model
        # None (or fusion off): the root is the regressor's path alone.
        self.fusion = RootFusion(odometry, model.manifest.rate_hz) if odometry and odometry.fusion else None
        self.window_frames = model.window_frames
        self.hop_frames = model.cfg.hop_frames
        self.lookahead_frames = model.cfg.lookahead_frames
        self.rate_hz = model.manifest.rate_hz
        self.reset()

    def reset(self) -> None:
        """Forget the history, the trajectory and the counters."""
        self._prev_x0: np.ndarray | None = None  # (W, D) normalised x0 of the last window, world frame
        self._prev_t_s = np.zeros(0)  # (W,) device times of the last window, s
        self._last_emit_t_s = -np.inf  # device time of the newest emitted pose, s
        self._last_index = -1  # index of the newest emitted pose
        self._root_m: np.ndarray | None = None  # regressor root of the newest emitted pose, m, world frame
        if self.fusion is not None:
            self.fusion.reset()
        self.windows_run = 0
        self.restarts = 0
        self.clock_restarts = 0

    def _history(self, t_s: np.ndarray) -> tuple[int, np.ndarray]:
        """(H, known_x0 (W, D)): the window's leading frames already emitted, matched by device time.

        A window after a gap shorter than its history keeps what it shares with the last one; after a longer
        gap or a device clock reset (times went back: the aligner re-anchored) H = 0 and the history restarts.
        """
        W, tol = self.window_frames, 0.5 / self.rate_hz
        known_x0 = np.zeros((W, self.model.state_dim), dtype=np.float32)
        if self._prev_x0 is None:
            return 0, known_x0
        went_back = bool(t_s[-1] < self._prev_t_s[-1] - tol)
        if went_back:
            log.info(
                "window time went back %.3f s: restarting the pose history", self._prev_t_s[-1] - t_s[-1]
            )
            self._last_emit_t_s = -np.inf
        H = int(np.searchsorted(t_s, self._last_emit_t_s + tol))  # t_s[:H] <= newest emitted time
        pos = np.clip(np.searchsorted(self._prev_t_s, t_s[:H] - tol), 0, W - 1)
        if H and not np.allclose(self._prev_t_s[pos], t_s[:H], rtol=0.0, atol=tol):
            H = 0  # not the frames the last window saw (cannot happen with a WindowBuffer): no history
        if H == 0:
            self.restarts += 1
            self.clock_restarts += went_back
        known_x0[:H] = self._prev_x0[pos[:H]]
        return H, known_x0

    def update(self, window: InsoleWindow) -> list[PoseFrame]:
        """Run one hop on the newest window; returns the poses of the newly finished frames, oldest first.

        Args:
            window: the newest W frames (``WindowBuffer.latest()``), W = the manifest's window_frames.
        Returns:
            One PoseFrame per window frame up to W-1-L newer than the last emitted pose: ``hop_frames``
            when called every hop; W - L on the first call; [] (and no model run) when there is none.
            ``index`` counts frames by device time, so it jumps over frames lost in a gap.
        Raises:
            ValueError: the window does not have W frames.
        """
        W, L = self.window_frames, self.lookahead_frames
        if window.t_s.shape != (W,):
            raise ValueError(
                f"InsoleWindow has {window.t_s.shape[0]} frames: the model needs window_frames = {W}"
            )
        t_s = window.t_s.astype(np.float64)
        if self._prev_x0 is not None and abs(t_s[-1] - self._prev_t_s[-1]) < 0.5 / self.rate_hz:
            return []
        H, known_x0 = self._history(t_s)
        channels = window.model_channels()  # (W, 50)
        heading = 0.0
        if self.model.canonical_heading:
            heading = float(window_heading_rad(foot_heading_rad(window.feet[:, :, SL_QUAT]),
                                               channels if self.model.heading_from_contact else None))  # fmt: skip
            channels = rotate_model_channels(channels, -heading)
            known_x0 = self._turn(known_x0, -heading)
        ins = self.model.norm.norm_insole(channels)
        x0 = self.model.sample(
            ins, np.arange(W) < H, known_x0
        )  # (W, D) normalised, = known_x0 on known frames
        disp_m = self.model.norm.denorm_disp(self.model.displacement(ins)).astype(
            np.float64
        )  # (W, 3) m/frame
        if heading:
            x0, disp_m = self._turn(x0, heading), rotate_z(disp_m, heading)
        joints_rel_m = self.model.norm.denorm_joints(x0)  # (W, 22, 3) root-relative, m
        joints_rel_m[:, 0] = 0.0  # the representation's root is the origin by definition
        if self._root_m is None:  # very first window: start on the floor at the origin
            self._root_m = np.array([0.0, 0.0, -float(joints_rel_m[0, :, 2].min())]) - disp_m[0]
        start = max(H, int(np.searchsorted(t_s, self._last_emit_t_s + 0.5 / self.rate_hz)))
        frames = self._emit(window, joints_rel_m, disp_m, start, W - L)
        self._prev_x0, self._prev_t_s = x0, t_s
        self.windows_run += 1
        return frames

    def _turn(self, x_norm: np.ndarray, angle_rad: float) -> np.ndarray:
        """(W, D) normalised joints turned about Z by angle (in metres: exact for any normalisation)."""
        norm = self.model.norm
        return norm.norm_joints(rotate_z(norm.denorm_joints(x_norm), angle_rad))

    def _emit(self, window: InsoleWindow, joints_rel_m: np.ndarray, disp_m: np.ndarray, start: int,
              stop: int) -> list[PoseFrame]:  # fmt: skip
        """PoseFrames of window frames [start, stop): global joints = root-relative joints + integrated root."""
        assert self._root_m is not None
        degraded = bool(window.stale.any())  # any stale frame in the window shaped this hop's poses
        roots = self._root_m + np.cumsum(disp_m[start:stop], axis=0)  # (n, 3) m
        contact = window.feet[:, :, IX_CONTACT] > 0.5  # (W, 2)
        foot_rate_dps = np.linalg.norm(window.feet[:, :, SL_GYRO], axis=-1).astype(np.float32)  # (W, 2)
        foot_track = window.feet[:, :, SL_ODOMETRY]  # (W, 2, 7)
        # Height: integrating the vertical displacement open loop drifts (measured: +0.5 m in 19 s). While a foot
        # has pressure contact the floor is known: the lowest foot joint (the toe base, where mocap puts the
        # floor) stands at z = 0. Only flight phases (no contact) keep the integrated height.
        for k, j in enumerate(range(start, stop)):
            if contact[j].any():
                lowest = float(joints_rel_m[j, _FOOT_JOINTS, 2].min())
                shift = -lowest - roots[k, 2]
                roots[k:, 2] += shift
        t0_s = (
            self._last_emit_t_s
            if np.isfinite(self._last_emit_t_s)
            else window.t_s[start] - 1.0 / self.rate_hz
        )
        shown = roots.copy()  # (n, 3) m: the emitted root, fused with the feet's odometry when on
        velocity = disp_m[start:stop] * self.rate_hz  # (n, 3) m/s: the emitted root's, so it integrates to it
        if self.fusion is not None:
            for k, j in enumerate(range(start, stop)):
                before = self.fusion.correction_m
                shown[k] = self.fusion.update(roots[k], joints_rel_m[j], window.feet[j])
                velocity[k, :2] += (self.fusion.correction_m - before) * self.rate_hz
        frames = []
        for k, j in enumerate(range(start, stop)):
            frames.append(PoseFrame(
                index=self._last_index + max(1, round((window.t_s[j] - t0_s) * self.rate_hz)) if k == 0
                else frames[-1].index + max(1, round((window.t_s[j] - window.t_s[j - 1]) * self.rate_hz)),
                t_s=float(window.t_s[j]), joints_m=(joints_rel_m[j] + shown[k]).astype(np.float32),
                root_velocity_m_s=velocity[k].astype(np.float32),
                contact=contact[j].copy(), degraded=degraded, foot_rate_dps=foot_rate_dps[j],
                foot_track=foot_track[j].copy(),
            ))  # fmt: skip
        if frames:
            self._root_m, self._last_index, self._last_emit_t_s = roots[-1], frames[-1].index, frames[-1].t_s
        return frames
