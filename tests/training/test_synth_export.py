"""Synthetic exports look like real OpenGo text exports and re-parse through the runtime's reader."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import pytest
from s2m.moticon_writer import ExportHeader, column_line
from s2m.synth import LAYOUT_RELPATH, NuisanceParams, SynthConfig, synthesize, write_recording

from edge.moticon_export import read_moticon_export
from edge.samples import Side
from tests.training.synth_clips import spinning_clip


@pytest.fixture(scope="module")
def cfg(shared_dir: Path) -> SynthConfig:
    # Frequent nuisances so that a short clip has one-sided rows, gaps and a late-starting insole.
    nuisance = NuisanceParams(one_sided_rate=0.02, gap_rate=0.02, late_start_max_s=0.5)
    return SynthConfig(insole_size=7, layout_path=shared_dir / LAYOUT_RELPATH, seed=11, nuisance=nuisance)


def _header_lines(path: Path) -> list[str]:
    with path.open(encoding="utf-8") as f:
        return [line.rstrip("\n") for line in f if line.startswith("#")]


def test_column_line_matches_real_export_exactly(moticon_exports: list[Path]) -> None:
    for path in moticon_exports:
        assert _header_lines(path)[-1] == column_line()


def test_written_export_has_real_header_keys_in_order(
    tmp_path: Path, cfg: SynthConfig, moticon_exports: list[Path]
) -> None:
    rec = synthesize(spinning_clip(20.0), cfg)
    out = tmp_path / "a.txt"
    write_recording(rec, out, seed=cfg.seed, start=dt.datetime(2024, 5, 6, 7, 8, 9, 123000))
    ours, real = _header_lines(out), _header_lines(moticon_exports[0])
    assert [h.split(":")[0] for h in ours] == [h.split(":")[0] for h in real]
    assert ours[0] == "# Start time: 06.05.2024 07:08:09.123"
    assert ours[3] == "# Size: 7"
    assert ours[5] == "# Name: 240506_07:08:09"


def test_written_export_reparses_without_warnings(tmp_path: Path, cfg: SynthConfig) -> None:
    rec = synthesize(spinning_clip(20.0), cfg)
    out = tmp_path / "b.txt"
    write_recording(rec, out, seed=cfg.seed)
    parsed = read_moticon_export(out)
    assert parsed.warnings == []
    assert parsed.rate_hz == 100.0 and parsed.header.insole_size == 7
    kept = np.flatnonzero(rec.row_kept)
    assert len(parsed.frames) == kept.size < rec.t_s.size  # some 20 ms gaps
    for side in Side:
        t, ch = parsed.foot_array(side)
        rows = kept[rec.present[side.index, kept]]
        assert t.size == rows.size < kept.size  # one-sided rows are empty for this foot
        assert np.allclose(t, rec.t_s[rows], atol=1e-9)
        assert np.allclose(ch, rec.channels()[side.index, rows], atol=1e-6)


def test_written_export_number_formats(tmp_path: Path, cfg: SynthConfig, moticon_exports: list[Path]) -> None:
    rec = synthesize(spinning_clip(20.0), cfg)
    out = tmp_path / "c.txt"
    write_recording(rec, out, seed=cfg.seed)

    def full_row(line: str) -> bool:  # both feet present, no step event
        return line.endswith("\t\t") and "\t\t" not in line[:-2]

    ours = next(line for line in out.read_text(encoding="utf-8").splitlines()[9:] if full_row(line))
    real = next(
        line for line in moticon_exports[0].read_text(encoding="utf-8").splitlines()[9:] if full_row(line)
    )
    ours_fields, real_fields = ours.split("\t"), real.split("\t")
    assert len(ours_fields) == len(real_fields) == 53
    for a, b in zip(ours_fields, real_fields, strict=True):
        assert len(a.partition(".")[2]) == len(b.partition(".")[2]), (a, b)  # same number of decimals


def test_written_export_is_deterministic_under_seed(tmp_path: Path, cfg: SynthConfig) -> None:
    clip = spinning_clip(20.0)
    paths = [tmp_path / f"{i}.txt" for i in range(3)]
    for path, seed in zip(paths, (5, 5, 6), strict=True):
        write_recording(synthesize(clip, SynthConfig(**{**cfg.__dict__, "seed": seed})), path, seed=seed)
    assert paths[0].read_bytes() == paths[1].read_bytes()
    assert paths[0].read_bytes() != paths[2].read_bytes()


def test_export_header_duration_format() -> None:
    header = ExportHeader(dt.datetime(2023, 9, 27, 10, 21, 14, 922000), "SN1", "SN2", 7)
    lines = header.lines(77.5)
    assert lines[1] == "# Duration: 01:17.500"
    assert lines[2] == "# Sensor insoles: Left SN1, Right SN2"


@pytest.mark.parametrize("rate_hz", [200.0, 30.0])
def test_write_export_refuses_times_two_decimals_cannot_hold(tmp_path: Path, rate_hz: float) -> None:
    """The time column has 2 decimals: 200 Hz rows would collide (the reader drops every second one as not
    after the previous) and 30 Hz rows would jitter by up to 5 ms (read back as 50 Hz)."""
    from s2m.moticon_writer import write_export

    n = 12
    header = ExportHeader(dt.datetime(2024, 1, 1), "SN1", "SN2", 7)
    args = (np.arange(n) / rate_hz, np.zeros((2, n, 25)), np.ones((2, n), bool), np.zeros((2, n), int))
    with pytest.raises(ValueError, match=r"x\.txt: row 1 time .*10 ms grid"):
        write_export(tmp_path / "x.txt", header, *args)
    assert not (tmp_path / "x.txt").exists()



def test_synth_cli_refuses_two_clips_of_one_name(shared_dir: Path, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    from s2m.synth import main

    walk = (shared_dir / "data" / "mocap" / "cmu_asfamc_ethanngam" / "35_01.bvh").read_text()
    for d in ("a", "b"):
        (tmp_path / d).mkdir()
        (tmp_path / d / "take.bvh").write_text(walk)
    with pytest.raises(SystemExit) as e:  # both would write o/take.txt: one of them lost
        main([str(tmp_path / "a" / "take.bvh"), str(tmp_path / "b" / "take.bvh"), "--out", str(tmp_path / "o")])
    assert e.value.code == 2 and "the same name" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_a_skeleton_missing_a_canonical_joint_is_a_clear_error(shared_dir: Path) -> None:
    from s2m.bvh import BvhSkeleton, read_bvh
    from s2m.mocap import canonical_spec

    skel = read_bvh(shared_dir / "data" / "mocap" / "cmu_asfamc_ethanngam" / "35_01.bvh").skeleton
    cut = BvhSkeleton(tuple("rtoes_cut" if n == "rtoes" else n for n in skel.names), skel.parents, skel.offsets,
                      skel.channels)  # fmt: skip
    with pytest.raises(ValueError, match=r"x.bvh: the skeleton lacks joints \['rtoes'\]"):
        canonical_spec(cut, "x.bvh")
