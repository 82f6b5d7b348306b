"""``s2m-stream-sweep``: accuracy of the runtime's streaming path over K x hop x lookahead x float/int8.

Every configuration runs the exported ONNX model through ``edge.pose_stream.StreamingPoseEstimator`` exactly
as edge-run streams it (s2m.evaluate.StreamingReconstructor), on the held-out split; the offline 200-step
float reference (paper-style autoregressive inpainting, torch) is the first row. Writes a markdown table and
prints every row as one JSON object on the last line.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from edge.cli import INPUT_ERRORS, atomic_write, fail, file_problem
from edge.config import EdgeConfig, FootLockConfig, ModelConfig, OdometryConfig, merge, parse_override
from edge.errors import ConfigError
from edge.model import load_manifest
from s2m.data import DEFAULT_DATASET_DIR, load_split
from s2m.eval_report import split_takes
from s2m.evaluate import StreamingReconstructor, TorchReconstructor, evaluate_takes, json_ready

log = logging.getLogger(__name__)

METRICS = ("mpjpe_cm", "mpjpe_legs_cm", "mpjve_legs_cm_s", "mrpe_cm", "drift_pct", "skating_cm_s", "jitter_m_s3")


def _row(label: str, res: dict[str, Any], **cfg: Any) -> dict[str, Any]:
    summary = res["summary"]
    row: dict[str, Any] = {"config": label, **cfg}
    for m in METRICS:
        if m in summary:
            row[m] = summary[m].mean if hasattr(summary[m], "mean") else summary[m]
    row["ms_per_window"] = res["cost"].get("ms_per_window")
    return row


def _data_delay_ms(cfg: ModelConfig, fps: float) -> float:
    """The latency a schedule adds on top of processing (edge-run --bench's ``data_delay_ms``)."""
    return 1e3 * cfg.data_delay_frames / fps


def sweep(model_dir: Path, run_dir: Path | None, data: Path, split: str, limit: int | None,
          steps: list[int], hops: list[int], lookaheads: list[int], precisions: list[str],
          foot_lock: bool = False, variants: Sequence[tuple[str, EdgeConfig]] = ()) -> list[dict[str, Any]]:  # fmt: skip
    """Every configuration's mean metrics over the split (first row: the 200-step offline reference)."""
    load_manifest(model_dir)  # a folder without a model fails before the split is read
    takes = split_takes(load_split(data / f"{split}.npz"), limit)
    rows = []
    if run_dir is not None:
        ref = TorchReconstructor(run_dir, 200, None, 0, "best")
        rows.append(
            _row("offline torch K=200 (reference)", evaluate_takes(ref, takes), steps=200, precision="float")
        )
    for k, hop, look, prec in itertools.product(steps, hops, lookaheads, precisions):
        recon = StreamingReconstructor.from_dir(
            model_dir, k, hop_frames=hop, lookahead_frames=look, precision=prec, odometry=OdometryConfig()
        )
        res = evaluate_takes(recon, takes)
        delay = _data_delay_ms(ModelConfig(hop_frames=hop, lookahead_frames=look), recon.fps)
        rows.append(_row(recon.label, res, steps=k, hop=hop, lookahead=look, precision=prec, data_delay_ms=delay))
        log.info("%s", rows[-1])
    if foot_lock:  # the shipped configuration (edge-run defaults): raw, smoothing alone, smoothing + foot lock
        cfg, base = ModelConfig(), EdgeConfig()
        finishes: list[tuple[EdgeConfig | None, str]] = [
            (None, ""), (dataclasses.replace(base, foot_lock=FootLockConfig(enabled=False)), ""), (base, ""),
            *((c, f" {text}") for text, c in variants),
        ]  # fmt: skip
        for finish, suffix in finishes:
            recon = StreamingReconstructor.from_dir(model_dir, cfg.steps, precision=cfg.precision, finish=finish,
                                                    odometry=OdometryConfig())  # fmt: skip
            label = recon.label + suffix
            lock_on = finish is not None and finish.foot_lock.enabled
            rows.append(_row(label, evaluate_takes(recon, takes), steps=cfg.steps, foot_lock=lock_on,
                             data_delay_ms=_data_delay_ms(cfg, recon.fps)))  # fmt: skip
            log.info("%s", rows[-1])
    return rows


def write_table(rows: list[dict[str, Any]], path: Path, header: str) -> None:
    cols = ["config", "data_delay_ms", *METRICS, "ms_per_window"]
    lines = [header, "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        cells = [r["config"]] + [("" if r.get(c) is None else f"{r[c]:.2f}") for c in cols[1:]]
        lines.append("| " + " | ".join(cells) + " |")
    with atomic_write(path) as f:  # the old table stays whole until the new one is
        f.write("\n".join(lines) + "\n")


def _variant(text: str, section: str = "") -> tuple[str, EdgeConfig]:
    """``smoothing.min_cutoff_hz=1,foot_lock.body_share=0`` -> (text, edge-run's config with those overrides),
    typed and checked like edge-run's --set; ``section`` prefixes every key (``--foot-lock-variant``)."""
    nested: dict[str, dict[str, Any]] = {}
    try:
        for item in text.split(","):
            sec, key, value = parse_override(f"{section}.{item}" if section else item)
            nested.setdefault(sec, {})[key] = value
        return text, merge(EdgeConfig(), nested, f"variant {text!r}")
    except ConfigError as e:
        raise argparse.ArgumentTypeError(str(e)) from e


def _lock_variant(text: str) -> tuple[str, EdgeConfig]:
    return _variant(text, "foot_lock")


def _ints(text: str) -> list[int]:
    return [int(v) for v in text.split(",")]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="s2m-stream-sweep", description=__doc__.split("\n\n")[0])
    ap.add_argument("model", type=Path, help="exported model dir (manifest.json)")
    ap.add_argument("--run", type=Path, help="training run dir for the offline K=200 reference row")
    ap.add_argument("--data", type=Path, default=Path(DEFAULT_DATASET_DIR))
    ap.add_argument("--split", default="test")
    ap.add_argument("--limit", type=int, help="only the first N takes")
    ap.add_argument("--steps", type=_ints, default=[1, 2, 4])
    ap.add_argument("--hops", type=_ints, default=[1, 5])
    ap.add_argument("--lookaheads", type=_ints, default=[0, 5])
    ap.add_argument("--precisions", default="float,int8")
    ap.add_argument(
        "--foot-lock", action="store_true", help="also edge-run's output chain: raw, smoothing alone, smoothing + foot lock"
    )
    ap.add_argument(
        "--foot-lock-variant",
        action="append",
        default=[],
        type=_lock_variant,
        metavar="KEY=V,...",
        help="with --foot-lock: one more row with these [foot_lock] overrides (repeatable)",
    )
    ap.add_argument(
        "--variant",
        action="append",
        default=[],
        type=_variant,
        metavar="SECTION.KEY=V,...",
        help="with --foot-lock: one more row of edge-run's chain with these overrides, e.g. smoothing.beta_hz_per_m_s=5",
    )
    ap.add_argument("--out", type=Path, default=Path("docs/results/streaming.md"))
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if problem := file_problem(args.out):  # before the sweep, not after it
        ap.error(f"--out {args.out}: {problem}")
    header = (f"# Streaming accuracy: {args.model} on {args.data}/{args.split}.npz"
              f"{f' (first {args.limit} takes)' if args.limit else ''}\n\nmean over takes; cm, cm/s; "
              "regenerate: s2m-stream-sweep " + " ".join(argv if argv is not None else sys.argv[1:]))  # fmt: skip
    try:
        rows = sweep(args.model, args.run, args.data, args.split, args.limit, args.steps, args.hops,
                     args.lookaheads, args.precisions.split(","), args.foot_lock,
                     args.foot_lock_variant + args.variant)  # fmt: skip
        write_table(rows, args.out, header)
    except INPUT_ERRORS as e:  # no model / another manifest format, a split that is no npz, a full disk
        return fail("s2m-stream-sweep", e)
    print(json.dumps(json_ready(rows)))
    return 0
