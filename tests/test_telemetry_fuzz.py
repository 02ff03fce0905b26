"""Damaged copies of every real sample (truncated, byte-flipped; made here in a temp folder,
seeded) give a clear ``UserError`` or a partial table, never another exception."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from uvrsab_gcs.errors import UserError
from uvrsab_gcs.telemetry import TelemetryTable, read_telemetry

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
TEL = DATA / "telemetry"
SAMPLES = ["px4/sample_log_small.ulg", "px4/sample_px4_events.ulg", "ardupilot/test.BIN", "ardupilot/vtol.tlog",
           "dji/mavic_mini.SRT", "dji/p4_rtk.SRT", "dji/mavic_air2.srt", "dji/air2s.srt", "dji/mavic_2_style.SRT",
           "dji/old_format.SRT", "../brighton_beach/telemetry.csv"]
pytestmark = pytest.mark.realdata


def damaged_copies(src: Path, folder: Path, seed: int) -> list[Path]:
    """Three truncations and three byte-flip variants of ``src``."""
    raw = src.read_bytes()
    rng = np.random.default_rng(seed)
    out = []
    for frac in (0.013, 0.37, 0.81):
        p = folder / f"trunc_{frac}_{src.name}"
        p.write_bytes(raw[: max(1, int(len(raw) * frac))])
        out.append(p)
    for k, flips in enumerate((1, 20, 400)):
        buf = bytearray(raw)
        # keep the first bytes for half the cases so the format is still recognised and the reader runs
        lo = 16 if k < 2 else 0
        for pos in rng.integers(lo, len(buf), flips):
            buf[pos] ^= int(rng.integers(1, 256))
        p = folder / f"flip_{flips}_{src.name}"
        p.write_bytes(bytes(buf))
        out.append(p)
    return out


def _check(path: Path) -> str:
    try:
        table = read_telemetry(path)
    except UserError as exc:
        assert str(exc) and "\n" not in str(exc)
        return "error"
    assert isinstance(table, TelemetryTable) and len(table) > 0
    assert np.all(np.diff(table.t_s) >= 0)
    lat = table["lat"][np.isfinite(table["lat"])]
    assert np.all(np.abs(lat) <= 90)
    return "table"


@pytest.mark.slow
@pytest.mark.parametrize("sample", SAMPLES)
def test_damaged_samples_never_raise_other_exceptions(sample, tmp_path):
    src = TEL / sample
    if not src.exists():
        pytest.skip(f"real sample {src} is absent (../shared/data not mounted)")
    copies = damaged_copies(src, tmp_path, seed=SAMPLES.index(sample))
    outcomes = [_check(p) for p in copies]
    # the 81 % truncation keeps most records, so every reader gives a partial table there: at
    # least half the intact log's samples and none it does not have, from the same start
    assert outcomes[2] == "table"
    full, partial = read_telemetry(src), read_telemetry(copies[2])
    assert 0.5 * len(full) <= len(partial) <= len(full)
    assert partial.t_s[0] == pytest.approx(full.t_s[0]) and partial.t_s[-1] <= full.t_s[-1] + 1e-9


def test_damaged_photo_folder(tmp_path):
    folder = DATA / "brighton_beach"
    if not folder.exists():
        pytest.skip("brighton_beach is absent (../shared/data not mounted)")
    photos = sorted(folder.glob("*.JPG"))[:3]
    for p in photos:
        shutil.copyfile(p, tmp_path / p.name)
    raw = photos[1].read_bytes()
    (tmp_path / photos[1].name).write_bytes(raw[:2000])  # EXIF cut off mid-way
    buf = bytearray(photos[2].read_bytes())
    rng = np.random.default_rng(5)
    for pos in rng.integers(2, 4000, 200):
        buf[pos] ^= 0xFF
    (tmp_path / photos[2].name).write_bytes(bytes(buf))
    table = read_telemetry(tmp_path)
    assert len(table) == 3
    assert table["lat"][table.names.index(photos[0].name)] == pytest.approx(46.84260708, abs=1e-7)
