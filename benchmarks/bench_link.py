"""Link benchmark: 200-item mission upload time, and upload under packet loss.

Baseline: MAVSDK's own ``MissionRaw.upload_mission`` (no progress, no verification) on the
same connection; project: ``Link.upload`` (upload with progress, then download and compare).
Then the loss sweep: a ``LossyUdpRelay`` between the simulated vehicle and the link drops each
datagram with probability p in both directions; each row says whether the verified upload
succeeded, how long it took and, if not, how it failed.

    .venv/bin/python benchmarks/bench_link.py [--items 200] [--losses 0,0.1,0.2,0.3,0.4] [--repeat 3]
"""

from __future__ import annotations

import argparse
import asyncio
import math
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from simlogs.vehicle import NoiseModel, SimVehicle  # noqa: E402
from uvrsab_gcs.geo import LocalFrame  # noqa: E402
from uvrsab_gcs.link import Link, LinkError  # noqa: E402
from uvrsab_gcs.link.relay import LossyUdpRelay, free_udp_port  # noqa: E402

HOME = (26.5123, 80.2329, 126.0)


def items(n: int) -> list[dict]:
    f = LocalFrame(*HOME)
    out = []
    for i in range(n):
        lat, lon, _ = f.to_wgs84(2.0 * (i % 20), 3.0 * (i // 20), 0.0)
        out.append(dict(seq=i, frame=6, command=22 if i == 0 else 16, current=int(i == 0), autocontinue=1,
                        param1=0.0, param2=1.0, param3=0.0, param4=math.nan, x=int(round(float(lat) * 1e7)),
                        y=int(round(float(lon) * 1e7)), z=10.0, mission_type=0))
    return out


async def one(loss: float, n: int, seed: int, baseline: bool, timeout_s: float | None = None,
              attempts: int = 3) -> tuple[bool, float, str]:
    gcs_port = free_udp_port()
    t0 = time.perf_counter()
    with LossyUdpRelay(gcs_port, loss=loss, seed=seed) as relay:
        v = SimVehicle(f"udpout://127.0.0.1:{relay.vehicle_port}", home=HOME, noise=NoiseModel(0.0, 0.0),
                       transfer_timeout_s=timeout_s)
        task = asyncio.create_task(v.run())
        link = None
        try:
            link = await Link.connect(f"udpin://127.0.0.1:{gcs_port}", timeout_s=20, transfer_timeout_s=timeout_s)
            await link.wait_healthy(20)
            its = items(n)
            t0 = time.perf_counter()
            if baseline:
                from mavsdk.asyncio.plugins.mission_raw import MissionItem

                await link._mission_raw.upload_mission([MissionItem(**i) for i in its])
            else:
                await link.upload(its, attempts=attempts)
            return True, time.perf_counter() - t0, ""
        except LinkError as exc:
            return False, time.perf_counter() - t0, str(exc)
        except Exception as exc:  # the baseline raises MAVSDK's own errors
            return False, time.perf_counter() - t0, f"{type(exc).__name__}: {exc}"
        finally:
            if link is not None:
                await link.close()
            v.stop()
            await asyncio.wait_for(task, 15)


async def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--items", type=int, default=200)
    ap.add_argument("--losses", default="0,0.05,0.1,0.2,0.3,0.4")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--transfer-timeout-s", default="default,0.1",
                    help="MAVSDK per-step timeouts to sweep ('default' is MAVSDK's 0.5 s)")
    ap.add_argument("--attempts", type=int, default=3, help="Link.upload attempts")
    a = ap.parse_args()
    print(f"upload of {a.items} items on loopback UDP ({a.repeat} runs each)")
    for label, base in (("baseline MissionRaw.upload_mission", True), ("Link.upload (+progress, verify)", False)):
        times = [(await one(0.0, a.items, s, base))[1] for s in range(a.repeat)]
        print(f"  {label:40s} median {statistics.median(times) * 1000:7.1f} ms  (min {min(times) * 1000:.1f})")
    for to in a.transfer_timeout_s.split(","):
        timeout_s = None if to == "default" else float(to)
        print(f"\nverified upload through a lossy relay (loss each direction), MAVSDK timeout {to}, "
              f"{a.attempts} attempts")
        print(f"  {'loss':>5s}  {'ok':>5s}  {'median s':>8s}  failure")
        for loss in [float(x) for x in a.losses.split(",")]:
            rows = [await one(loss, a.items, s, False, timeout_s, a.attempts) for s in range(a.repeat)]
            ok = sum(r[0] for r in rows)
            fails = sorted({r[2] for r in rows if not r[0]})
            print(f"  {loss:5.0%}  {ok}/{len(rows)}  {statistics.median(r[1] for r in rows):8.2f}  "
                  f"{'; '.join(fails)[:160]}", flush=True)


if __name__ == "__main__":
    from uvrsab_gcs.link import quiet_mavsdk

    quiet_mavsdk()
    asyncio.run(main())
