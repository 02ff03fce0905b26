"""Survey throughput: N synthetic flights through ``uvrsab batch`` with 1 and with 2 local workers.

    .venv/bin/python benchmarks/bench_batch.py [--flights 4] [--resolution 320x180] [--frames 40]
                                               [--stage NAME]... [--keep DIR]

It renders one flight per capture mode of the demo pair (``--frames`` video frames at 4 fps), lists
them round-robin as ``--flights`` flights of a survey, and processes the survey (ingest + stages +
report, one Dask task per flight) three times from scratch:

* 1 worker, its stages on 1 thread (the per-core baseline),
* 1 worker, its stages on all cores (what the stages' own threads give: OpenCV, BLAS, COLMAP),
* N workers (N = cores), each stage on cores / N threads.

It prints wall time, flights per hour, the speed-up over both 1-worker runs, CPU seconds per
flight, and the per-stage wall times per flight from ``results.json`` (mean over flights by mode),
which the README's projection is made from. The load average is printed beside the timings: the
machine may be shared.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import statistics
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from uvrsab_gcs.batch import run_batch

MODES = ("roof", "frontal", "in-between")


def render(root: Path, width: int, height: int, frames: int) -> None:
    from simlogs.synthetic import FlightSettings, synthetic_flight

    for mode in MODES:
        if not (root / mode / "video.mp4").exists():
            synthetic_flight(None, mode, ["A", "B"], root / mode,
                             FlightSettings(fps=4.0, width_px=width, height_px=height, max_frames=frames))


def write_survey(root: Path, n: int) -> Path:
    path = root / f"survey_{n}.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["name", "video", "log", "mission", "srt"])
        for i in range(n):
            m = MODES[i % len(MODES)]
            w.writerow([f"{i:03d}-{m}", f"{m}/video.mp4", f"{m}/flight.tlog", f"{m}/mission.json", f"{m}/flight.SRT"])
    return path


def run(survey: Path, out: Path, workers: int, threads: int, stages) -> dict:
    shutil.rmtree(out, ignore_errors=True)
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    summary = run_batch(survey, out, "local", workers, stages, None, threads)
    wall = time.perf_counter() - t0
    return {"workers": workers, "threads": threads, "wall_s": wall, "summary": summary,
            "load_before": load0, "load_after": os.getloadavg()[0]}


def stage_times(records: list[dict]) -> dict[str, dict[str, float]]:
    """mode -> stage -> mean wall seconds per flight (stages that ran ok)."""
    acc: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        mode = (r.get("capture") or {}).get("mode")
        for name, e in r.get("stages", {}).items():
            if e.get("status") == "ok":
                acc[mode][name].append(float(e.get("wall_s") or 0.0))
    return {m: {s: statistics.mean(v) for s, v in st.items()} for m, st in acc.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--flights", type=int, default=4)
    ap.add_argument("--resolution", default="320x180")
    ap.add_argument("--frames", type=int, default=40, help="video frames rendered per flight (4 fps)")
    ap.add_argument("--stage", action="append", default=None, help="stages to run (default: all)")
    ap.add_argument("--keep", type=Path, default=None, help="render into / reuse this folder")
    ap.add_argument("--pair-frames", default="roof=154,frontal=442,in-between=255",
                    help="frames ingested from the full flights of one pair, for the projection (default: the "
                         "demo pair's flights as flown by 'uvrsab demo', videos of 154, 221 and 85 s, at the "
                         "default ingest rates of 1, 2 and 3 frames/s)")
    args = ap.parse_args()
    w, h = (int(x) for x in args.resolution.split("x"))
    cores = os.cpu_count() or 1
    root = args.keep or Path(tempfile.mkdtemp(prefix="bench_batch_"))
    root.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    render(root / "flights", w, h, args.frames)
    print(f"rendered {len(MODES)} flights {w}x{h}, {args.frames} frames each, in {time.perf_counter() - t0:.0f} s")
    survey = write_survey(root / "flights", args.flights)
    runs = [run(survey, root / "out-1w-1t", 1, 1, args.stage),
            run(survey, root / f"out-1w-{cores}t", 1, cores, args.stage),
            run(survey, root / f"out-{cores}w-1t", cores, 1, args.stage)]
    base_1t, base_all = runs[0]["wall_s"], runs[1]["wall_s"]
    print(f"\n{args.flights} flights, stages: {', '.join(args.stage) if args.stage else 'all installed'}; "
          f"{cores} cores")
    print(f"{'workers':>7} {'threads':>7} {'wall s':>8} {'flights/h':>9} {'vs 1w1t':>7} {'vs 1w':>6} "
          f"{'CPU s/flight':>12} {'failed':>6} {'cluster start s':>15} {'load avg':>13}")
    for r in runs:
        s = r["summary"]
        cpu = statistics.mean(float(f.get("cpu_s") or 0) for f in s.flights)
        print(f"{r['workers']:>7} {r['threads']:>7} {r['wall_s']:>8.1f} {3600 * args.flights / r['wall_s']:>9.0f} "
              f"{base_1t / r['wall_s']:>6.2f}x {base_all / r['wall_s']:>5.2f}x {cpu:>12.1f} {s.counts['failed']:>6} "
              f"{s.startup_s:>15.1f} "
              f"{r['load_before']:>6.1f}->{r['load_after']:<5.1f}")
    for r in runs:
        for f in r["summary"].flights:
            if f["status"] == "failed":
                print(f"  failed ({r['workers']}w): {f['name']}: {f.get('error')}")
    print("\nper-stage wall seconds per flight (1 worker, 1 thread), by mode:")
    times = stage_times(runs[0]["summary"].flights)
    for mode, st in sorted(times.items()):
        total = sum(st.values())
        parts = ", ".join(f"{k} {v:.2f}" for k, v in sorted(st.items(), key=lambda kv: -kv[1]))
        print(f"  {mode}: {parts} (stages {total:.1f} s)")
    ingest_report = {m: statistics.mean(float(f["wall_s"]) - sum(times.get(m, {}).values())
                                        for f in runs[0]["summary"].flights if f["capture"].get("mode") == m)
                     for m in times}
    print("  ingest + report + task overhead per flight: " +
          ", ".join(f"{m} {v:.1f} s" for m, v in sorted(ingest_report.items())))
    frames = {f["capture"].get("mode"): sum(e["kept"] for e in json.loads(
        (Path(f["dataset"]) / "frames.json").read_text())["frames"]) for f in runs[0]["summary"].flights}
    print("  frames ingested per flight: " + ", ".join(f"{m} {n}" for m, n in sorted(frames.items())))
    print("  stage seconds per ingested frame: " + "; ".join(
        f"{m}: " + ", ".join(f"{k} {v / max(1, frames.get(m, 1)):.3f}" for k, v in sorted(st.items()))
        for m, st in sorted(times.items())))
    status = defaultdict(set)
    for f in runs[0]["summary"].flights:
        for k, e in f.get("stages", {}).items():
            status[k].add(e.get("status"))
    print("  stage outcomes: " + ", ".join(f"{k} {'/'.join(sorted(v))}" for k, v in sorted(status.items())))
    project(runs[0]["summary"].flights, frames, args.pair_frames, cores)
    print(f"\nfiles: {root}")


def project(records: list[dict], frames: dict[str, int], pair_frames: str, cores: int) -> None:
    """A district of 1,000 buildings (500 pairs, a roof, a frontal and an in-between flight each)
    from the measured CPU seconds per ingested frame of every step (ingest, each stage, report)."""
    per_frame: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        mode = (r.get("capture") or {}).get("mode")
        for step, cpu in (r.get("cpu_s_by_step") or {}).items():
            per_frame[mode][step].append(cpu / max(1, frames.get(mode, 1)))
    full = {m: int(n) for m, n in (kv.split("=") for kv in pair_frames.split(","))}
    print(f"\nCPU seconds per ingested frame (1 worker, 1 thread), and per full flight ({pair_frames} frames):")
    pair_cpu, by_step = 0.0, defaultdict(float)
    for mode, steps in sorted(per_frame.items()):
        mean = {k: statistics.mean(v) for k, v in steps.items()}
        flight = {k: v * full.get(mode, 0) for k, v in mean.items()}
        pair_cpu += sum(flight.values())
        for k, v in flight.items():
            by_step[k] += v
        print(f"  {mode}: " + ", ".join(f"{k} {v:.3f}" for k, v in sorted(mean.items(), key=lambda kv: -kv[1]))
              + f" -> {sum(flight.values()):.0f} CPU s per flight")
    if not pair_cpu:
        return
    total = 500 * pair_cpu
    top = max(by_step, key=by_step.get)
    print(f"  one pair (3 flights): {pair_cpu:.0f} CPU s; dominant step: {top} ({100 * by_step[top] / pair_cpu:.0f} %)")
    for label, workers in ((f"one laptop ({cores} cores)", cores), ("50 workers (1 core each)", 50)):
        print(f"  1,000 buildings (500 pairs, 1,500 flights) on {label}: {total / workers / 3600:.1f} h "
              f"({total / 3600:.0f} CPU h in all)")


if __name__ == "__main__":
    main()
