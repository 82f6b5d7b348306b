"""The canonical 22-joint skeleton of Step2Motion: the one place its joint order is stated.

Y-up, metres, +Z forward, hips root (reference templates: ../shared/data/reference/skeletons/*.bvh).
Training, export manifests and every pose sink use this order.
"""

from __future__ import annotations

JOINT_NAMES: tuple[str, ...] = (
    "Hips",
    "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase",
    "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase",
    "Spine", "Spine1", "Spine3", "Neck", "Head",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand",
)  # fmt: skip

# Parent index of each joint (-1 = root), in JOINT_NAMES order.
PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 12, 11, 14, 15, 16, 11, 18, 19, 20)

NUM_JOINTS = len(JOINT_NAMES)
JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINT_NAMES)}

# Body-part tokens of the paper (§3.4): left leg, right leg, rest of body (root included in the rest).
LEFT_LEG_JOINTS: tuple[int, ...] = (1, 2, 3, 4)
RIGHT_LEG_JOINTS: tuple[int, ...] = (5, 6, 7, 8)
REST_JOINTS: tuple[int, ...] = (0, *range(9, 22))


def _mirror_index() -> tuple[int, ...]:
    """Each joint's left/right counterpart (itself for the spine and head)."""
    swap = {"Left": "Right", "Right": "Left"}
    out = []
    for name in JOINT_NAMES:
        side = next((s for s in swap if name.startswith(s)), None)
        out.append(JOINT_INDEX[swap[side] + name[len(side) :]] if side else JOINT_INDEX[name])
    return tuple(out)


# (22,) index of each joint's mirror twin: the left/right swap of a mirror image (training's mirror augmentation,
# the runtime's mirror average).
MIRROR_INDEX: tuple[int, ...] = _mirror_index()

assert NUM_JOINTS == 22 and len(PARENTS) == NUM_JOINTS
