"""Joint positions -> bone rotations and back, on the canonical 22-joint skeleton (shared by the VMC, VRChat and
BVH sinks).

Frames (all right-handed except Unity's):

- *runtime* (:mod:`edge.pose`): X forward, Y left, Z up, metres.
- *canonical* (:mod:`edge.skeleton`, BVH, training): X left, Y up, Z forward, metres. ``c = (y, z, x)`` of runtime.
- *Unity* (VRChat, VMC): left-handed, X right, Y up, Z forward: ``u = (-x, y, z)`` of canonical.

Rotations are *global* per joint relative to the T-pose: ``G_j = I`` for every joint means the body stands in
:class:`RestPose` (facing +Z canonical, arms along +-X, legs down). FK: ``p_child = p_j + G_j @ offset_child``.
Local rotations are ``L_j = G_parent^T G_j`` (the root's is its global). Twist about each bone is chosen
consistently: thighs/upper arms from the knee/elbow plane (blending to minimal twist when the limb is
straight), the spine and neck from the hip and shoulder lines, Hips and Spine3 from their three children (Kabsch),
every other bone by the shortest arc from its parent; leaf joints (toes, head, hands) copy their parent.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from edge.pose import PoseFrame
from edge.rotations import cross, frame_rotation, kabsch, norm, normalize, shortest_arc
from edge.skeleton import JOINT_INDEX, NUM_JOINTS, PARENTS

log = logging.getLogger(__name__)

# T-pose offsets from the parent, canonical frame, m: the UPSkeleton S1 (AMASS) template rounded to mm, with the
# limbs exactly straight (legs down, arms along +-X) as VRM's normalised T-pose expects.
_HALF: dict[str, tuple[float, float, float]] = {
    "UpLeg": (0.081, 0.0, 0.0), "Leg": (0.0, -0.426, 0.0), "Foot": (0.0, -0.416, 0.0),
    "ToeBase": (0.0, -0.075, 0.169),
    "Shoulder": (0.030, 0.079, 0.0), "Arm": (0.136, 0.0, 0.0), "ForeArm": (0.287, 0.0, 0.0), "Hand": (0.236, 0.0, 0.0),
}  # fmt: skip
_CENTRE: dict[str, tuple[float, float, float]] = {
    "Hips": (0.0, 0.0, 0.0), "Spine": (0.0, 0.099, -0.011), "Spine1": (0.0, 0.111, 0.0),
    "Spine3": (0.0, 0.202, 0.004), "Neck": (0.0, 0.140, 0.0), "Head": (0.0, 0.094, 0.0),
}  # fmt: skip
HEAD_TOP_M = 0.13  # Head joint (skull base) to crown, approx.: stature = floor-to-Head-joint + this

_CHILDREN: tuple[tuple[int, ...], ...] = tuple(
    tuple(c for c in range(NUM_JOINTS) if PARENTS[c] == j) for j in range(NUM_JOINTS)
)
CLUSTERS = (JOINT_INDEX["Hips"], JOINT_INDEX["Spine3"])  # joints with several children: Kabsch fits
_J = JOINT_INDEX
_X = np.array([1.0, 0.0, 0.0])
# Hinged limbs: root joint of the limb -> (middle joint, distal joint, rest hinge axis in the canonical frame).
# The rest hinge is rest_upper x (direction the lower bone takes when flexed: knees back -Z, elbows forward +Z).
_HINGES: dict[int, tuple[int, int, np.ndarray]] = {
    _J["LeftUpLeg"]: (_J["LeftLeg"], _J["LeftFoot"], _X),
    _J["RightUpLeg"]: (_J["RightLeg"], _J["RightFoot"], _X),
    _J["LeftArm"]: (_J["LeftForeArm"], _J["LeftHand"], np.array([0.0, -1.0, 0.0])),
    _J["RightArm"]: (_J["RightForeArm"], _J["RightHand"], np.array([0.0, 1.0, 0.0])),
}
_HINGE_FULL_SIN = np.sin(np.deg2rad(20.0))  # limb bend above which the hinge plane alone sets the twist
# Spine-like joints: weight of the shoulder line (vs the hip line) in the lateral axis that sets their twist.
_SPINE_TWIST = {_J["Spine"]: 1.0 / 3.0, _J["Spine1"]: 2.0 / 3.0, _J["Neck"]: 1.0}


def _default_offsets() -> np.ndarray:
    out = np.zeros((NUM_JOINTS, 3))
    for name, j in JOINT_INDEX.items():
        if name in _CENTRE:
            out[j] = _CENTRE[name]
        else:
            side, part = ("Left", name[4:]) if name.startswith("Left") else ("Right", name[5:])
            out[j] = _HALF[part]
            out[j, 0] *= 1.0 if side == "Left" else -1.0
    return out


@dataclass(frozen=True)
class RestPose:
    """The T-pose: (22, 3) float64 offsets from each joint's parent, canonical frame, m (root row = 0)."""

    offsets_c: np.ndarray

    @classmethod
    def default(cls) -> RestPose:
        return cls(_default_offsets())

    @property
    def lengths_m(self) -> np.ndarray:
        """(22,) bone lengths, m (0 for the root)."""
        return np.linalg.norm(self.offsets_c, axis=-1)

    def tpose_positions_c(self) -> np.ndarray:
        """(22, 3) T-pose joint positions with the Hips at the origin, canonical frame, m."""
        return forward_kinematics(np.broadcast_to(np.eye(3), (NUM_JOINTS, 3, 3)), self.offsets_c, np.zeros(3))

    def stature_m(self) -> float:
        """Standing height estimate: lowest T-pose joint to the Head joint, plus :data:`HEAD_TOP_M`, m."""
        p = self.tpose_positions_c()
        return float(p[_J["Head"], 1] - p[:, 1].min() + HEAD_TOP_M)


class RestPoseEstimator:
    """Fits a :class:`RestPose` to observed poses: mean bone lengths on the T-pose directions, and the mean
    shape of the two multi-child clusters (Hips, Spine3) after a Kabsch alignment to the T-pose.

    ``update`` stops learning after ``max_frames`` frames, so the rest pose (and every scale derived from it)
    settles instead of wandering.
    """

    def __init__(self, max_frames: int = 300) -> None:
        self.max_frames = max_frames
        self._dirs = normalize(_default_offsets())
        self.reset()

    def reset(self) -> None:
        self.frames = 0
        self._length_sum = np.zeros(NUM_JOINTS)
        self._cluster_sum = np.zeros((NUM_JOINTS, 3))

    def update(self, positions_c: np.ndarray) -> None:
        """Accumulate one (22, 3) canonical-frame pose (finite values only; the caller checks)."""
        if self.frames >= self.max_frames:
            return
        bones = positions_c[1:] - positions_c[list(PARENTS[1:])]
        lengths = np.concatenate([[0.0], np.linalg.norm(bones, axis=-1)])
        self._length_sum += lengths
        for c in CLUSTERS:
            kids = list(_CHILDREN[c])
            seen = positions_c[kids] - positions_c[c]
            rot = kabsch(self._dirs[kids] * lengths[kids, None], seen)
            self._cluster_sum[kids] += seen @ rot  # rot^T applied to each row: back into the T-pose frame
        self.frames += 1

    @property
    def rest(self) -> RestPose:
        """The current estimate; :meth:`RestPose.default` before any frame."""
        if self.frames == 0:
            return RestPose.default()
        offsets = self._dirs * (self._length_sum / self.frames)[:, None]
        for c in CLUSTERS:
            kids = list(_CHILDREN[c])
            offsets[kids] = self._cluster_sum[kids] / self.frames
        return RestPose(offsets)


def runtime_to_canonical(v: np.ndarray) -> np.ndarray:
    """(..., 3) runtime (X fwd, Y left, Z up) -> canonical (X left, Y up, Z fwd) vectors."""
    return np.asarray(v, dtype=np.float64)[..., [1, 2, 0]]


def canonical_to_runtime(v: np.ndarray) -> np.ndarray:
    """(..., 3) canonical -> runtime vectors (inverse of :func:`runtime_to_canonical`)."""
    return np.asarray(v, dtype=np.float64)[..., [2, 0, 1]]


def canonical_to_unity(v: np.ndarray) -> np.ndarray:
    """(..., 3) canonical -> Unity (left-handed: X right, Y up, Z forward) vectors: x is negated."""
    out = np.array(v, dtype=np.float64)
    out[..., 0] = 0.0 - out[..., 0]  # 0 - x, not -x: no -0.0 on the wire
    return out


def canonical_to_unity_rotation(rot_c: np.ndarray) -> np.ndarray:
    """(..., 3, 3) canonical-frame rotations expressed in Unity's frame: ``M R M`` with ``M = diag(-1, 1, 1)``."""
    m = np.array([-1.0, 1.0, 1.0])
    return rot_c * m[:, None] * m[None, :]


def canonical_to_unity_quat(quat_wxyz: np.ndarray) -> np.ndarray:
    """(..., 4) (w, x, y, z) of a canonical rotation -> the same rotation in Unity: (w, x, -y, -z)."""
    q = np.array(quat_wxyz, dtype=np.float64)
    q[..., 2:] = 0.0 - q[..., 2:]  # 0 - v, not -v: no -0.0 on the wire
    return q


def _hinge_secondary(j: int, pos: np.ndarray, inherited: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(..., 3) the twist-setting axis of a hinged limb's root joint ``j``: the hinge of the limb's bend,
    blended into the minimal-twist hinge while the limb is nearly straight (the bend plane is undefined)."""
    mid, distal, rest_hinge = _HINGES[j]
    upper, lower = pos[..., mid, :] - pos[..., j, :], pos[..., distal, :] - pos[..., mid, :]
    bend = cross(normalize(upper), normalize(lower))
    weight = np.clip(norm(bend)[..., None] / _HINGE_FULL_SIN, 0.0, 1.0)
    minimal = shortest_arc(inherited @ offsets[mid], upper) @ inherited
    fallback = minimal @ rest_hinge
    blend = weight * normalize(bend) + (1.0 - weight) * fallback
    ok = norm(blend)[..., None] > 1e-6
    return np.where(ok, blend, fallback)


def solve_rotations(positions_c: np.ndarray, rest: RestPose) -> np.ndarray:
    """Global rotations (..., 22, 3, 3) of every joint, from joint positions (..., 22, 3), canonical frame.

    Bone *directions* are reproduced exactly (cluster shapes in the least-squares sense); lengths come from
    ``rest``, so FK reproduces the input wherever its bone lengths and cluster shapes match the rest pose.
    """
    pos = np.asarray(positions_c, dtype=np.float64)
    batch = pos.shape[:-2]
    glob = np.empty((*batch, NUM_JOINTS, 3, 3))
    eye = np.broadcast_to(np.eye(3), (*batch, 3, 3))
    off = rest.offsets_c
    hip_line = normalize(pos[..., _J["LeftUpLeg"], :] - pos[..., _J["RightUpLeg"], :])
    shoulder_line = normalize(pos[..., _J["LeftArm"], :] - pos[..., _J["RightArm"], :])
    for j in range(NUM_JOINTS):
        inherited = glob[..., PARENTS[j], :, :] if PARENTS[j] >= 0 else eye
        kids = _CHILDREN[j]
        if not kids:
            glob[..., j, :, :] = inherited
        elif j in CLUSTERS:
            seen = pos[..., list(kids), :] - pos[..., j : j + 1, :]
            glob[..., j, :, :] = kabsch(np.broadcast_to(off[list(kids)], seen.shape), seen)
        else:
            child = kids[0]
            seen = pos[..., child, :] - pos[..., j, :]
            if j in _HINGES:
                secondary = _hinge_secondary(j, pos, inherited, off)
                glob[..., j, :, :] = frame_rotation(seen, secondary, off[child], _HINGES[j][2])
            elif j in _SPINE_TWIST:
                w = _SPINE_TWIST[j]
                glob[..., j, :, :] = frame_rotation(
                    seen, (1 - w) * hip_line + w * shoulder_line, off[child], _X
                )
            else:
                glob[..., j, :, :] = shortest_arc(inherited @ off[child], seen) @ inherited
    return glob


def local_rotations(global_rot: np.ndarray) -> np.ndarray:
    """(..., 22, 3, 3) local rotations ``G_parent^T G_j`` (the root keeps its global rotation)."""
    local = np.array(global_rot, dtype=np.float64)
    parents = np.array(PARENTS[1:])
    local[..., 1:, :, :] = np.swapaxes(global_rot[..., parents, :, :], -1, -2) @ global_rot[..., 1:, :, :]
    return local


def forward_kinematics(local_rot: np.ndarray, offsets_c: np.ndarray, root_c: np.ndarray) -> np.ndarray:
    """Joint positions (..., 22, 3) from local rotations (..., 22, 3, 3), rest offsets (22, 3) and the root
    position (..., 3), canonical frame, m."""
    local_rot = np.asarray(local_rot, dtype=np.float64)
    glob = np.empty_like(local_rot)
    pos = np.empty((*local_rot.shape[:-3], NUM_JOINTS, 3))
    for j, p in enumerate(PARENTS):
        if p < 0:
            glob[..., j, :, :], pos[..., j, :] = local_rot[..., j, :, :], root_c
        else:
            glob[..., j, :, :] = glob[..., p, :, :] @ local_rot[..., j, :, :]
            pos[..., j, :] = pos[..., p, :] + glob[..., p, :, :] @ offsets_c[j]
    return pos


@dataclass(frozen=True)
class SolvedPose:
    """One pose with its bone rotations.

    Attributes:
        positions_c: (22, 3) float64 joint positions, canonical frame, m.
        global_rot_c: (22, 3, 3) float64 global joint rotations vs the T-pose, canonical frame.
        rest: the rest pose the rotations were solved against.
    """

    positions_c: np.ndarray
    global_rot_c: np.ndarray
    rest: RestPose


class PoseSolver:
    """Solves each :class:`~edge.pose.PoseFrame` once, however many sinks ask (pass one instance to all).

    The rest pose is learnt from the first ``rest_frames`` valid frames (:class:`RestPoseEstimator`).
    :meth:`prepare` solves a hop's poses in one vectorised pass (the per-joint loop costs the same for 1 or
    n frames), so the sinks that then ask for each pose find it ready.
    """

    def __init__(self, rest_frames: int = 300) -> None:
        self.estimator = RestPoseEstimator(rest_frames)
        self._ready: list[tuple[PoseFrame, SolvedPose | None]] = []  # the last prepared/solved poses

    def prepare(self, poses: list[PoseFrame]) -> None:
        """Solve ``poses`` (oldest first) together; later :meth:`solve` calls for them are lookups."""
        finite = [p for p in poses if np.all(np.isfinite(p.joints_m))]
        ready: dict[int, SolvedPose | None] = {}
        if finite:
            pos_c = runtime_to_canonical(np.stack([p.joints_m for p in finite]))  # (n, 22, 3)
            for one in pos_c:
                self.estimator.update(one)
            rest = self.estimator.rest
            rot = solve_rotations(pos_c, rest)  # (n, 22, 3, 3)
            for k, p in enumerate(finite):
                ready[id(p)] = SolvedPose(pos_c[k], rot[k], rest) if np.all(np.isfinite(rot[k])) else None
        self._ready = [(p, ready.get(id(p))) for p in poses]

    def solve(self, pose: PoseFrame) -> SolvedPose | None:
        """The solved pose, or None when the frame has non-finite joints (the caller counts the skip)."""
        for known, solved in self._ready:
            if known is pose:
                return solved
        self.prepare([pose])
        return self._ready[0][1]
