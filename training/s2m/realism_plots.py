"""PNG plots of the realism report (matplotlib, headless; small files)."""

from __future__ import annotations

import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from s2m import gait_cycles as gc

log = logging.getLogger(__name__)

DPI = 60
_ROWS = (("force / BW", gc.FORCE), ("CoP X (stance)", None), ("acc X [g]", 16), ("acc Y [g]", 17),
         ("acc Z [g]", 18), ("gyro X [dps]", 19), ("gyro Y [dps]", 20), ("gyro Z [dps]", 21))  # fmt: skip


def _band(ax: plt.Axes, x: np.ndarray, data: np.ndarray, color: str, label: str) -> None:
    mean, std = data.mean(0), data.std(0)
    ax.plot(x, mean, color=color, lw=1.4, label=label)
    ax.fill_between(x, mean - std, mean + std, color=color, alpha=0.15, lw=0)


def plot_waveforms(real: dict[str, gc.CycleSet], synth: dict[str, gc.CycleSet], physio: gc.CycleSet,
                   path: Path) -> None:  # fmt: skip
    """Mean ± std cycle waveforms: one column per real walk, one row per channel."""
    tags = list(real)
    fig, axes = plt.subplots(
        len(_ROWS), len(tags), figsize=(3.3 * len(tags), 1.55 * len(_ROWS)), sharex="row"
    )
    x_cyc = np.linspace(0, 100, gc.CYCLE_POINTS)
    x_st = np.linspace(0, 100, gc.STANCE_POINTS)
    for j, tag in enumerate(tags):
        for i, (name, ch) in enumerate(_ROWS):
            ax = axes[i, j]
            if ch is None:
                _band(ax, x_st, real[tag].stance_cop_x, "k", "real")
                _band(ax, x_st, synth[tag].stance_cop_x, "tab:red", "synthetic")
            else:
                _band(ax, x_cyc, real[tag].cycle[:, :, ch], "k", "real")
                _band(ax, x_cyc, synth[tag].cycle[:, :, ch], "tab:red", "synthetic")
                if ch == gc.FORCE:
                    _band(ax, x_cyc, physio.cycle[:, :, ch], "tab:blue", "PhysioNet")
            ax.tick_params(labelsize=7)
            if j == 0:
                ax.set_ylabel(name, fontsize=8)
            if i == 0:
                ax.set_title(f"{tag}: real {real[tag].cadence_spm:.0f} / synth {synth[tag].cadence_spm:.0f} spm",
                             fontsize=8)  # fmt: skip
    axes[0, 0].legend(fontsize=6, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("% gait cycle (CoP: % stance)", fontsize=7)
    fig.tight_layout(pad=0.4)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def plot_cadence_speed(synth: list[tuple[float, float]], physio: list[tuple[float, float]],
                       real: dict[str, float], path: Path) -> None:  # fmt: skip
    """Cadence (steps/min) vs speed (m/s); real Moticon walks have no speed: drawn as horizontal lines."""
    fig, ax = plt.subplots(figsize=(4.6, 3.2))
    if synth:
        ax.scatter(*zip(*synth, strict=True), s=12, color="tab:red", label="synthetic (CMU walks)")
    if physio:
        ax.scatter(*zip(*physio, strict=True), s=16, color="tab:blue", marker="s", label="PhysioNet controls")
    for tag, cad in real.items():
        ax.axhline(cad, color="k", lw=0.8, ls="--")
        ax.text(0.02, cad + 1, f"real {tag} (speed unknown)", fontsize=7, transform=ax.get_yaxis_transform())
    ax.set_xlabel("speed [m/s]", fontsize=8)
    ax.set_ylabel("cadence [steps/min]", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout(pad=0.4)
    fig.savefig(path, dpi=DPI + 20)
    plt.close(fig)


def plot_cell_share(real: dict[str, np.ndarray], synth: dict[str, np.ndarray], path: Path) -> None:
    """Per-cell share of the summed mean pressure, real vs synthetic, one panel per walk."""
    tags = list(real)
    fig, axes = plt.subplots(1, len(tags), figsize=(3.4 * len(tags), 2.6), sharey=True)
    cells = np.arange(1, 17)
    for ax, tag in zip(np.atleast_1d(axes), tags, strict=True):
        ax.bar(cells - 0.2, real[tag], width=0.4, color="k", label="real")
        ax.bar(cells + 0.2, synth[tag], width=0.4, color="tab:red", label="synthetic")
        ax.set_title(tag, fontsize=8)
        ax.set_xticks(cells)
        ax.tick_params(labelsize=6)
        ax.set_xlabel("cell", fontsize=7)
    np.atleast_1d(axes)[0].set_ylabel("share of mean pressure", fontsize=7)
    np.atleast_1d(axes)[0].legend(fontsize=7)
    fig.tight_layout(pad=0.4)
    fig.savefig(path, dpi=DPI + 20)
    plt.close(fig)
