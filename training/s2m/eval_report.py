"""Per-take scoring, tables (paper Tables 1-3 style, markdown) and figures (Fig. 3 leg trajectories, Fig. 6 root error) of s2m-eval.

Input everywhere: a list of *results*, one per model, as returned by :func:`s2m.evaluate.evaluate_takes`:
``{"label", "per_take": [{"name", "group", "frames", <metric>: float}], "summary": {metric: Summary},
"cost": {...}, "recs": [Reconstruction] (optional)}``. Values are mean(std) over takes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from s2m.data import Split
from s2m.metrics import (
    Summary,
    anchored_disp_m,
    pooled_over_frames,
    root_aligned,
    root_errors_cm,
    summarize,
    take_metrics,
)

POSE_COLUMNS = (
    ("mpjpe_cm", "MPJPE (cm)"),
    ("mpjpe_legs_cm", "MPJPE_legs (cm)"),
    ("mpjve_legs_cm_s", "MPJVE_legs (cm/s)"),
    ("mpjpe_legs_heading_cm", "MPJPE_legs, heading aligned (cm)"),
)
ROOT_COLUMNS = (("mrpe_cm", "MRPE (cm)"), ("drift_pct", "drift (% of distance)"),
                ("skating_cm_s", "foot skating (cm/s)"), ("jitter_m_s3", "jitter (m/s^3)"))  # fmt: skip


def split_takes(split: Split, limit: int | None) -> list[dict[str, Any]]:
    """Per take (first ``limit``): name, subject, category, group and its (F, ...) arrays."""
    ends = np.append(split.take_start[1:], split.n_frames)
    takes = []
    for k, (a, b) in enumerate(zip(split.take_start, ends)):
        cat = str(split.take_category[k])
        group = "dance" if "dance" in cat.lower() else ("locomotion" if cat in ("walk", "run") else cat)
        takes.append({"name": str(split.take_name[k]), "subject": str(split.take_subject[k]), "category": cat,
                      "group": group, "insole": split.insole[a:b], "joints": split.joints[a:b],
                      "root_disp": split.root_disp[a:b]})  # fmt: skip
        if split.foot_heading is not None:
            takes[-1]["foot_heading"] = split.foot_heading[a:b]
        if split.foot_track is not None:
            takes[-1]["foot_track"] = split.foot_track[a:b]
    return takes[:limit]


def summary_of(per_take: list[dict[str, Any]]) -> dict[str, Any]:
    """Metric -> Summary (mean/std over takes) for every numeric metric key."""
    keys = [k for k in per_take[0] if k not in ("name", "group", "category", "frames")] if per_take else []
    return {k: summarize([p[k] for p in per_take]) for k in keys}


def ground_truth_row(takes: list[dict[str, Any]], fps: float) -> dict[str, Any]:
    """The reference values of skating and jitter on the mocap itself (pose errors are 0 by definition)."""
    per = [{"name": t["name"], "group": t["group"], "category": t["category"], "frames": len(t["insole"]),
            **take_metrics(t["joints"], t["joints"], t["root_disp"], t["root_disp"], t["insole"], fps)}
           for t in takes]  # fmt: skip
    return {"label": "ground truth (mocap)", "per_take": per, "summary": summary_of(per), "cost": {},
            "reference_only": True}  # fmt: skip


def _row(label: str, summary: dict[str, Summary], columns: tuple[tuple[str, str], ...]) -> str:
    return (
        "| "
        + " | ".join([label] + [str(summary.get(k, Summary(np.nan, np.nan, 0))) for k, _ in columns])
        + " |"
    )


def markdown_table(results: list[dict[str, Any]], columns: tuple[tuple[str, str], ...], title: str) -> str:
    """One table: rows = models, cells mean(std) over takes."""
    head = "| model | " + " | ".join(h for _, h in columns) + " |"
    sep = "|" + "---|" * (len(columns) + 1)
    return "\n".join(
        [f"**{title}**", "", head, sep] + [_row(r["label"], r["summary"], columns) for r in results]
    )


# (per-take key, header, decimals): a drift change of a root-fusion rule is a few hundredths of a percent
PAIRED_METRICS = (("mpjpe_cm", "MPJPE (cm)", 1), ("mpjpe_legs_cm", "MPJPE_legs (cm)", 1),
                  ("mpjve_legs_cm_s", "MPJVE_legs (cm/s)", 1), ("mrpe_cm", "MRPE (cm)", 1),
                  ("drift_pct", "drift (%)", 2))  # fmt: skip


def paired_differences(ref: dict[str, Any], other: dict[str, Any]) -> dict[str, dict[str, float]]:
    """Per metric, other - ref over the takes both scored: mean, 95 % interval half-width, n, ref's wins.

    The takes are the same for every model, so the per-take difference removes the take-to-take spread that
    dominates each model's own std; half-width = 1.96 sd / sqrt(n) (normal approximation, n = takes). A win is
    a take where ref's value is lower. Metrics a model lacks (MRPE without displacement) are left out.
    """
    theirs = {p["name"]: p for p in other["per_take"]}
    out: dict[str, dict[str, float]] = {}
    for key, _, _ in PAIRED_METRICS:
        pairs = [(p.get(key, np.nan), theirs[p["name"]].get(key, np.nan)) for p in ref["per_take"]
                 if p["name"] in theirs]  # fmt: skip
        d = np.array([b - a for a, b in pairs if np.isfinite(a) and np.isfinite(b)], dtype=np.float64)
        if d.size < 2:
            continue
        half = 1.96 * float(d.std(ddof=1)) / float(np.sqrt(d.size))
        out[key] = {"mean": float(d.mean()), "ci95": half, "n": int(d.size), "ref_wins": int((d > 0).sum())}
    return out


def take_subsets(per_take: list[dict[str, Any]]) -> list[tuple[str, set[str]]]:
    """(name, take names): all takes, then each category group, and each category of a group of several (as
    :func:`category_table`); a subset that is all takes again is left out."""
    groups: dict[str, set[str]] = {}
    cats: dict[str, dict[str, set[str]]] = {}
    for p in per_take:
        groups.setdefault(p["group"], set()).add(p["name"])
        cats.setdefault(p["group"], {}).setdefault(p.get("category", p["group"]), set()).add(p["name"])
    everything = {p["name"] for p in per_take}
    out = [("all", everything)]
    for g in sorted(groups):
        parts = cats[g]
        out += [(g, groups[g])] + ([(f"{g}: {c}", parts[c]) for c in sorted(parts)] if len(parts) > 1 else [])
    return [out[0]] + [(n, names) for n, names in out[1:] if names != everything]


def paired_table(results: list[dict[str, Any]]) -> str:
    """Every model against the first, take by take (:func:`paired_differences`), over all takes and over each
    category (:func:`take_subsets`); empty with one model."""
    if len(results) < 2:
        return ""
    ref = results[0]
    title = (f"**Paired against {ref['label']} (same takes): other - first, mean +- 95 % interval; takes where the "
             "first is better**")
    lines = [title, "", "| takes | model | " + " | ".join(h for _, h, _ in PAIRED_METRICS) + " |",
             "|" + "---|" * (len(PAIRED_METRICS) + 2)]  # fmt: skip
    for subset, names in take_subsets(ref["per_take"]):
        only = [{**r, "per_take": [p for p in r["per_take"] if p["name"] in names]} for r in (ref, *results[1:])]
        for r in only[1:]:
            diff = paired_differences(only[0], r)
            cells = [f"{d['mean']:+.{n}f} +- {d['ci95']:.{n}f}; {d['ref_wins']}/{d['n']}" if (d := diff.get(k))
                     else "n/a" for k, _, n in PAIRED_METRICS]  # fmt: skip
            lines.append("| " + " | ".join([f"{subset} ({len(names)})", r["label"], *cells]) + " |")
    return "\n".join(lines)


def group_summaries(result: dict[str, Any], by: str = "group") -> dict[str, dict[str, Summary]]:
    """Category group (locomotion, dance, ...; ``by="category"``: walk, run, ...) -> metric -> Summary over
    that group's takes."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for p in result["per_take"]:
        groups.setdefault(p.get(by, p["group"]), []).append(p)
    keys = [k for k, _ in POSE_COLUMNS + ROOT_COLUMNS]
    return {g: {k: summarize([p[k] for p in ps]) for k in keys} for g, ps in sorted(groups.items())}


def category_table(results: list[dict[str, Any]]) -> str:
    """Table 3 style: per category group and model, the pose metrics; a group of several categories (locomotion:
    walk and run) also gets a row per category."""
    lines = ["**Per category (Table 3 style), mean(std) over takes**", "",
             "| category | model | takes | " + " | ".join(h for _, h in POSE_COLUMNS) + " | MRPE (cm) | drift (%) |",
             "|" + "---|" * (len(POSE_COLUMNS) + 5)]  # fmt: skip
    for r in results:
        parts = {}
        for p in r["per_take"]:
            parts.setdefault(p["group"], set()).add(p.get("category", p["group"]))
        cats = group_summaries(r, by="category")
        for g, s in group_summaries(r).items():
            rows = [(g, s)] + ([(f"{g}: {c}", cats[c]) for c in sorted(parts[g])] if len(parts[g]) > 1 else [])
            for name, t in rows:
                cells = [str(t[k]) for k, _ in POSE_COLUMNS] + [str(t["mrpe_cm"]), str(t["drift_pct"])]
                lines.append(f"| {name} | {r['label']} | {t['mpjpe_cm'].n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def pooled_summaries(result: dict[str, Any]) -> dict[str, dict[str, float]]:
    """Category group, and each category of a group of several (``"locomotion: run"``), ->
    :func:`s2m.metrics.pooled_over_frames` of its takes."""
    takes: dict[str, list[dict[str, Any]]] = {}
    for p in result["per_take"]:
        takes.setdefault(p["group"], []).append(p)
    cats: dict[str, list[dict[str, Any]]] = {}
    for g, ps in takes.items():
        by_cat: dict[str, list[dict[str, Any]]] = {}
        for p in ps:
            by_cat.setdefault(f"{g}: {p.get('category', g)}", []).append(p)
        if len(by_cat) > 1:
            cats.update(by_cat)
    return {g: pooled_over_frames(ps) for g, ps in sorted({**takes, **cats}.items())}


def pooled_table(results: list[dict[str, Any]]) -> str:
    """Per category group (and category) and model, the legs' errors and the drift pooled over frames."""
    title = ("**Pooled over frames** (the takes as one recording: every frame weighs alike; drift = summed end "
             "errors / summed path)")  # fmt: skip
    lines = [title, "",
             "| category | model | frames | MPJPE_legs (cm) | MPJVE_legs (cm/s) | drift (%) | path (m) |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in results:
        for g, s in pooled_summaries(r).items():
            lines.append(f"| {g} | {r['label']} | {s['frames']} | {s['mpjpe_legs_cm']:.2f} | "
                         f"{s['mpjve_legs_cm_s']:.2f} | {s['drift_pct']:.2f} | {s['path_m']:.1f} |")  # fmt: skip
    return "\n".join(lines)


def cost_table(results: list[dict[str, Any]]) -> str:
    """Reconstruction cost per model (CPU wall time of this run)."""
    lines = ["**Cost** (wall time of this run, torch CPU)", "",
             "| model | K | H | windows | s / take | ms / window | s per minute of data |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in results:
        c = r["cost"]
        if c:
            lines.append(f"| {r['label']} | {c.get('steps', '')} | {c.get('history', '')} | {c['windows']} | "
                         f"{c['s_per_take']} | {c['ms_per_window']} | {c['s_per_data_minute']} |")  # fmt: skip
    return "\n".join(lines)


def mean_curve(curves: list[np.ndarray], min_takes: int = 1) -> np.ndarray:
    """Frame-wise mean of curves of different lengths, up to the last frame that ``min_takes`` still reach."""
    n = max((len(c) for c in curves), default=0)
    stack = np.full((len(curves), n), np.nan)
    for i, c in enumerate(curves):
        stack[i, : len(c)] = c
    count = np.isfinite(stack).sum(0)
    keep = int(np.sum(count >= min_takes))
    return np.nanmean(stack[:, :keep], axis=0) if keep else np.zeros(0)


def plot_root_error(
    results: list[dict[str, Any]], takes: list[dict[str, Any]], fps: float, path: Path
) -> None:
    """Fig. 6: accumulated root position error (cm) over time, mean over takes, one panel per category group."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = sorted({t["group"] for t in takes})
    fig, axes = plt.subplots(1, len(groups), figsize=(5.5 * len(groups), 3.6), squeeze=False)
    for ax, g in zip(axes[0], groups):
        for r in results:
            recs = r.get("recs") or []
            curves = [root_errors_cm(anchored_disp_m(rec.root_disp_m, t["root_disp"]), t["root_disp"])
                      for rec, t in zip(recs, takes)
                      if t["group"] == g and rec.root_disp_m is not None]  # fmt: skip
            m = mean_curve(curves, min_takes=max(1, len(curves) // 4))
            if m.size:
                ax.plot(np.arange(m.size) / fps, m, label=r["label"])
        ax.set(title=f"{g}: accumulated root error", xlabel="time in take (s)", ylabel="root error (cm)")
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "no displacement model", ha="center", transform=ax.transAxes)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_leg_trajectories(results: list[dict[str, Any]], takes: list[dict[str, Any]], take_index: int,
                          fps: float, path: Path) -> None:  # fmt: skip
    """Fig. 3: root-aligned ankle and toe trajectories (forward X, height Z) of one take, ground truth vs models."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    take = takes[take_index]
    t = np.arange(len(take["joints"])) / fps
    fig, axes = plt.subplots(2, 2, figsize=(11, 5.5), sharex=True)
    for col, (side, ankle, toe) in enumerate((("left", 3, 4), ("right", 7, 8))):
        for row, (axis, name) in enumerate(((0, "forward X"), (2, "height Z"))):
            ax = axes[row, col]
            gt = root_aligned(take["joints"])
            ax.plot(t, gt[:, ankle, axis], "k-", lw=2, label="ground truth ankle")
            ax.plot(t, gt[:, toe, axis], "k:", lw=1.5, label="ground truth toe")
            for r in results:
                if r.get("recs"):
                    p = root_aligned(r["recs"][take_index].joints_m)
                    line = ax.plot(t, p[:, ankle, axis], lw=1, label=f"{r['label']} ankle")[0]
                    ax.plot(t, p[:, toe, axis], ":", lw=1, color=line.get_color())
            ax.set(title=f"{side} foot, {name} (root aligned)", ylabel="m")
            ax.grid(alpha=0.3)
    axes[1, 0].set_xlabel("time (s)")
    axes[1, 1].set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"leg joint trajectories: {take['name']} ({take['category']})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def json_summary(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Metric summaries (overall and per group) and cost of every model, JSON-ready."""
    preds = [r for r in results if not r.get("reference_only")]
    return {r["label"]: {"metrics": {k: s.as_dict() for k, s in r["summary"].items()},
                         "groups": {g: {k: s.as_dict() for k, s in gs.items()} for g, gs in group_summaries(r).items()},
                         "categories": {g: {k: s.as_dict() for k, s in gs.items()}
                                        for g, gs in group_summaries(r, by="category").items()},
                         "pooled": pooled_summaries(r),
                         "cost": r["cost"], **r.get("meta", {}),
                         **({"paired_vs_first": paired_differences(preds[0], r)} if any(r is q for q in preds[1:]) else {})}
            for r in results}  # fmt: skip


def write_report(results: list[dict[str, Any]], takes: list[dict[str, Any]], fps: float, out: Path,
                 header: str) -> list[Path]:  # fmt: skip
    """eval.md (all tables), root_error.png, leg_trajectories.png under out; returns the paths written."""
    out.mkdir(parents=True, exist_ok=True)
    md = out / "eval.md"
    loco = [i for i, t in enumerate(takes) if t["group"] == "locomotion"] or list(range(len(takes)))
    pick = max(loco, key=lambda i: len(takes[i]["joints"]))
    preds = [r for r in results if not r.get("reference_only")]  # the mocap row only in the root/motion table
    text = [header, "", markdown_table(preds, POSE_COLUMNS, "Pose accuracy (Table 1 style), mean(std) over takes"),
            "", markdown_table(results, ROOT_COLUMNS, "Root and motion quality (Table 2 style), mean(std) over takes"),
            "", category_table(preds), "", pooled_table(preds), "",
            *([paired_table(preds), ""] if len(preds) > 1 else []),
            cost_table(preds), "",
            "![accumulated root error](root_error.png)", "", "![leg trajectories](leg_trajectories.png)", ""]  # fmt: skip
    md.write_text("\n".join(text), encoding="utf-8")
    models = [r for r in results if r.get("recs")]
    plot_root_error(models, takes, fps, out / "root_error.png")
    plot_leg_trajectories(models, takes, pick, fps, out / "leg_trajectories.png")
    return [md, out / "root_error.png", out / "leg_trajectories.png"]
