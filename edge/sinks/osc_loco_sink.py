"""Creative ``/loco/...`` OSC namespace for TouchDesigner/Max-style tools.

Telemetry (per foot ``l`` / ``r``), one bundle per output frame, timetag set, float32 and int32 only::

    /loco/frame i            /loco/time f (device time, s)
    /loco/foot/{l,r}/pressure 16f (N/cm^2)   /force f (N)   /cop ff (normalised)   /contact i (0/1)
    /loco/foot/{l,r}/quat ffff (w x y z, foot -> world)    /acc_world fff (g, gravity removed)
    /loco/foot/{l,r}/stale i (1 while that insole delivers no data)
    /loco/foot/{l,r}/position fff (m, the insole IMU's odometry, edge.foot_odometry; that foot's own frame)
    /loco/foot/{l,r}/still i (1 while the foot is at zero velocity: the odometry's stance)
"""

from __future__ import annotations

from edge.config import OscConfig
from edge.samples import Side
from edge.sinks.osc_transport import OscMessage, OscSender, floats, ints
from edge.window import (
    IX_CONTACT,
    IX_FORCE,
    IX_ZERO_VELOCITY,
    SL_ACC_WORLD,
    SL_COP,
    SL_FOOT_POS,
    SL_PRESSURE,
    SL_QUAT,  # fmt: skip
    AlignedFrame,
)


def telemetry_messages(frame: AlignedFrame) -> list[OscMessage]:
    """The telemetry messages of one aligned frame."""
    out = [ints("/loco/frame", [frame.index]), floats("/loco/time", [frame.t_s])]
    for side in Side:
        v = frame.feet[side.index]
        base = f"/loco/foot/{side.value}"
        out += [
            floats(f"{base}/pressure", v[SL_PRESSURE]),
            floats(f"{base}/force", [v[IX_FORCE]]),
            floats(f"{base}/cop", v[SL_COP]),
            ints(f"{base}/contact", [int(v[IX_CONTACT] >= 0.5)]),
            floats(f"{base}/quat", v[SL_QUAT]),
            floats(f"{base}/acc_world", v[SL_ACC_WORLD]),
            ints(f"{base}/stale", [int(frame.stale[side.index])]),
            floats(f"{base}/position", v[SL_FOOT_POS]),
            ints(f"{base}/still", [int(v[IX_ZERO_VELOCITY] >= 0.5)]),
        ]
    return out


class LocoOscSink:
    """Sends ``/loco/...`` bundles to one host:port."""

    def __init__(self, cfg: OscConfig) -> None:
        self.cfg = cfg
        self.sender = OscSender(cfg.host, cfg.port)

    def send_frame(self, frame: AlignedFrame, timetag_s: float) -> None:
        messages = [ints("/loco/frame", [frame.index]), floats("/loco/time", [frame.t_s])]
        if self.cfg.telemetry:
            messages = telemetry_messages(frame)
        self.sender.send_bundle(messages, timetag_s)

    def close(self) -> None:
        self.sender.close()
