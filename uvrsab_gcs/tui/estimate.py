"""How long a Process run will take: a per-stage estimate before it runs, elapsed and remaining while it runs.

The model is one number per stage: **seconds of wall time per frame-megapixel** (the frames the stages
read times their size in megapixels). A stage's estimate is ``rate x frames x width x height / 1e6``.

The rates start from ``DEFAULT_S_PER_FRAME_MP``, derived from the README's measured CPU seconds per
ingested frame at 320x180 (0.0576 MP; ``benchmarks/bench_batch.py``: sfm 0.13 to 0.20, roof_mask
0.14, ingest 0.02 to 0.12, stitch 0.035, the others below 0.03), each divided by 0.0576. As a check, a
1280x720 roof flight of about 150 frames gives 2.86 x 150 x 0.92 = 6.6 min for sfm (issue 26 measured
8 of 13 minutes). After every run the screen records each stage's frames, megapixels and wall time
in ``$UVRSAB_CONFIG_DIR/stage_times.json`` (the last ``HISTORY_RUNS``); a stage with past runs is
estimated from the median rate of its last runs on this machine instead of the default.
"""

from __future__ import annotations

import json
import statistics
from dataclasses import dataclass
from pathlib import Path

from ..dataset import atomic_write_json
from .config import config_path

REF_MP = 320 * 180 / 1e6  # the frame size the README's per-frame CPU seconds were measured at
DEFAULT_S_PER_FRAME_MP = {  # README CPU s per frame at 320x180 / 0.0576 MP (see the module's text)
    "ingest": round(0.07 / REF_MP, 2),  # 0.02 to 0.12 s per frame (decoding, sharpness, sync)
    "sfm": round(0.165 / REF_MP, 2),  # 0.13 to 0.20
    "roof_mask": round(0.14 / REF_MP, 2),
    "stitch": round(0.035 / REF_MP, 2),
    "vegetation": round(0.03 / REF_MP, 2),  # "below 0.03 each": the bound
    "nse": round(0.03 / REF_MP, 2),
    "distance": round(0.03 / REF_MP, 2),
    "roof_area": round(0.03 / REF_MP, 2),
    "roof_layout": round(0.03 / REF_MP, 2),
}
OTHER_S_PER_FRAME_MP = round(0.03 / REF_MP, 2)  # a stage the README did not measure (a third-party one)
HISTORY_FILE = "stage_times.json"
HISTORY_RUNS = 20  # past runs of a stage the calibrated rate uses (the median of their rates)


@dataclass(frozen=True)
class Workload:
    """What the stages will read: ``frames`` frames of ``width_px`` x ``height_px``."""

    frames: int
    width_px: int
    height_px: int

    @property
    def frame_mp(self) -> float:
        return self.frames * self.width_px * self.height_px / 1e6

    def text(self) -> str:
        return f"{self.frames} frames at {self.width_px}x{self.height_px}"


def history_path() -> Path:
    return config_path().with_name(HISTORY_FILE)


def load_history() -> dict[str, list[dict]]:
    """``{stage: [{"frame_mp", "wall_s"}, ...]}`` of past runs (empty when none or unreadable)."""
    try:
        data = json.loads(history_path().read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(data, dict):
        return {}
    return {k: [r for r in v if isinstance(r, dict)] for k, v in data.items() if isinstance(v, list)}


def rate_s_per_frame_mp(stage: str, history: dict[str, list[dict]] | None = None) -> tuple[float, str]:
    """(seconds per frame-megapixel, where the number comes from) for ``stage``."""
    runs = []
    for r in (history or {}).get(stage, [])[-HISTORY_RUNS:]:
        try:
            mp, wall = float(r["frame_mp"]), float(r["wall_s"])
        except (KeyError, TypeError, ValueError):
            continue
        if mp > 0 and wall >= 0:
            runs.append(wall / mp)
    if runs:
        return statistics.median(runs), f"{len(runs)} past run{'s' if len(runs) > 1 else ''}"
    if stage in DEFAULT_S_PER_FRAME_MP:
        return DEFAULT_S_PER_FRAME_MP[stage], "README"
    return OTHER_S_PER_FRAME_MP, "default"


def estimate_s(stages: list[str], work: Workload, history: dict[str, list[dict]] | None = None) -> dict[str, float]:
    """Estimated wall seconds of each of ``stages`` on ``work``."""
    return {s: rate_s_per_frame_mp(s, history)[0] * work.frame_mp for s in stages}


def record_run(walls_s: dict[str, float], work: Workload) -> None:
    """Add a finished run's wall time per stage to the history (failures to write are ignored)."""
    if work.frame_mp <= 0:
        return
    data = load_history()
    for stage, wall in walls_s.items():
        if wall is None or wall < 0:
            continue
        data.setdefault(stage, []).append({"frame_mp": round(work.frame_mp, 3), "wall_s": round(float(wall), 3),
                                           "frames": work.frames, "size": f"{work.width_px}x{work.height_px}"})
        data[stage] = data[stage][-HISTORY_RUNS:]
    try:
        atomic_write_json(history_path(), data)
    except OSError:
        pass


def clock(seconds: float) -> str:
    """``m:ss`` (``h:mm:ss`` past an hour)."""
    s = max(0, int(round(seconds)))
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


def remaining_s(estimate: float | None, elapsed: float, fraction: float | None) -> float | None:
    """What is left of a running stage: from its progress once it has some (elapsed x (1 - f) / f),
    else its estimate less the time spent (never below zero)."""
    if fraction is not None and 0.05 <= fraction < 1.0 and elapsed > 1.0:
        return elapsed * (1.0 - fraction) / fraction
    if estimate is None:
        return None
    return max(0.0, estimate - elapsed)


def dataset_workload(dataset_dir: str | Path) -> Workload | None:
    """The kept frames of an ingested dataset and their size (``camera.json``, else ``frames.json``)."""
    root = Path(dataset_dir)
    try:
        frames = json.loads((root / "frames.json").read_text())
    except (OSError, ValueError):
        return None
    kept = sum(1 for f in frames.get("frames", []) if f.get("kept", True) and f.get("file"))
    w, h = frames.get("video_width_px"), frames.get("video_height_px")
    try:
        cam = json.loads((root / "camera.json").read_text())
        w, h = cam.get("frame_width_px") or w, cam.get("frame_height_px") or h
    except (OSError, ValueError):
        pass
    if kept and not (w and h):  # photos, or a dataset written without the video's size: the first frame's
        first = next((f["file"] for f in frames.get("frames", []) if f.get("kept", True) and f.get("file")), None)
        try:
            from PIL import Image

            with Image.open(root / first) as im:
                w, h = im.size
        except (OSError, TypeError, ValueError):
            return None
    if not (kept and w and h):
        return None
    return Workload(int(kept), int(w), int(h))


def video_workload(video: str | Path, mode: str | None) -> Workload | None:
    """The frames ingest will sample from ``video`` (its length at the mode's rate) and their size;
    ``None`` when the file is not a readable video."""
    from ..errors import UserError
    from ..ingest import default_fps_hz
    from ..ingest.video import probe_video

    try:
        info = probe_video(video)
    except (UserError, OSError):
        return None
    frames = max(1, int(info.duration_s * default_fps_hz(mode)))
    return Workload(frames, info.width_px, info.height_px)


def plan_lines(stages: list[str], work: Workload, history: dict[str, list[dict]] | None = None) -> list[str]:
    """The estimate as the Process screen shows it: the total, then a stage a line."""
    est = estimate_s(stages, work, history)
    sources = sorted({rate_s_per_frame_mp(s, history)[1] for s in stages})
    lines = [f"estimate {clock(sum(est.values()))} for {work.text()} (s per frame-MP from "
             f"{', '.join(sources)})"]
    lines += [f"  {s}: {clock(t)}" for s, t in est.items()]
    return lines
