"""Train the shipped roof + NSE segmenter (the ``learned`` backend of ``roof_mask`` and ``nse``).

One command, seeded, CPU (the torch extra: ``pip install .[train]``; torch is never needed to run
the model, onnxruntime is):

    nice -n 10 python -m plugins.roof_mask.train_learned --seed 0

It draws ``--samples`` labelled images from ``simlogs.labels`` (seeds ``0 .. samples-1``; the
held-out check in ``benchmarks/bench_learned.py`` uses seeds from ``HELD_OUT_SEED0``), trains a small
U-Net (``TinyUNet``: 3 levels, batch norm, about 57 k parameters) for ``--steps`` steps of random
crops, flips and quarter turns with cross-entropy (objects weighted up) plus a soft Dice term on
the objects, and exports it to ONNX (opset 17, any height and width that are multiples of 8) at
``uvrsab_gcs/learned/roof_nse_unet.onnx``, with a JSON beside it saying how it was made. The RID
roofs in ../shared/data are not used: nothing derived from them is shipped, and they stay a
held-out check for this model.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from uvrsab_gcs.models import LEARNED_CLASSES, LEARNED_MODEL

HELD_OUT_SEED0 = 1_000_000
CLASS_WEIGHTS = (1.0, 1.0, 3.0)


def make_net(width: int = 8):
    import torch
    from torch import nn

    def block(cin, cout):
        return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True),
                             nn.Conv2d(cout, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))

    class TinyUNet(nn.Module):
        def __init__(self, w=width, classes=len(LEARNED_CLASSES)):
            super().__init__()
            self.e1, self.e2, self.e3, self.mid = block(3, w), block(w, 2 * w), block(2 * w, 3 * w), block(3 * w, 4 * w)
            self.d3, self.d2, self.d1 = block(7 * w, 3 * w), block(5 * w, 2 * w), block(3 * w, w)
            self.head = nn.Conv2d(w, classes, 1)
            self.pool = nn.MaxPool2d(2)
            self.up = nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False)

        def forward(self, x):
            x = (x - 0.5) / 0.25
            a = self.e1(x)
            b = self.e2(self.pool(a))
            c = self.e3(self.pool(b))
            m = self.mid(self.pool(c))
            c = self.d3(torch.cat([self.up(m), c], 1))
            b = self.d2(torch.cat([self.up(c), b], 1))
            return self.head(self.d1(torch.cat([self.up(b), a], 1)))

    return TinyUNet()


def draw_samples(n: int, size_px: int, seed0: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` labelled images (RGB uint8 N x H x W x 3, labels N x H x W) from seeds seed0..seed0+n-1."""
    from simlogs.labels import labelled_sample

    xs, ys = [], []
    for k in range(n):
        s = labelled_sample(seed0 + k, (size_px, size_px))
        xs.append(s.image_bgr[..., ::-1])
        ys.append(s.labels)
    return np.stack(xs), np.stack(ys)


def batches(rng: np.random.Generator, x: np.ndarray, y: np.ndarray, batch: int, crop: int):
    n, h, w = y.shape
    while True:
        idx = rng.integers(n, size=batch)
        oy, ox = rng.integers(h - crop + 1), rng.integers(w - crop + 1)
        xb, yb = x[idx, oy:oy + crop, ox:ox + crop], y[idx, oy:oy + crop, ox:ox + crop]
        k = int(rng.integers(4))
        xb, yb = np.rot90(xb, k, (1, 2)), np.rot90(yb, k, (1, 2))
        if rng.random() < 0.5:
            xb, yb = xb[:, :, ::-1], yb[:, :, ::-1]
        yield (np.ascontiguousarray(xb.transpose(0, 3, 1, 2), np.float32) / 255.0, np.ascontiguousarray(yb, np.int64))


def train(seed: int, samples: int, steps: int, size_px: int, crop_px: int, batch: int, threads: int, out: Path,
          log=print) -> dict:
    import torch
    import torch.nn.functional as F

    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    rng = np.random.default_rng(seed)
    t0 = time.time()
    x, y = draw_samples(samples, size_px)
    t_data = time.time() - t0
    log(f"{samples} samples drawn in {t_data:.0f} s; class shares {np.bincount(y.ravel(), minlength=3) / y.size}")
    net = make_net()
    opt = torch.optim.AdamW(net.parameters(), lr=3e-3, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=3e-3, total_steps=steps, pct_start=0.1)
    weights = torch.tensor(CLASS_WEIGHTS)
    gen = batches(rng, x, y, batch, crop_px)
    net.train()
    for step in range(steps):
        xb, yb = next(gen)
        xb, yb = torch.from_numpy(xb), torch.from_numpy(yb)
        logits = net(xb)
        p_nse = logits.softmax(1)[:, 2]
        t_nse = (yb == 2).float()
        dice = 1 - (2 * (p_nse * t_nse).sum() + 1) / (p_nse.sum() + t_nse.sum() + 1)
        loss = F.cross_entropy(logits, yb, weight=weights) + 0.5 * dice
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        if step % 25 == 0 or step == steps - 1:
            log(f"step {step} loss {loss.item():.3f} ({time.time() - t0:.0f} s)")
    t_train = time.time() - t0 - t_data
    info = export(net, out)
    info.update({"seed": seed, "samples": samples, "sample_seeds": [0, samples - 1], "sample_px": size_px,
                 "crop_px": crop_px, "batch": batch, "steps": steps, "threads": threads,
                 "draw_s": round(t_data, 1), "train_s": round(t_train, 1), "torch": torch.__version__,
                 "classes": list(LEARNED_CLASSES), "training_data": "simlogs.labels (synthetic only; no RID)"})
    out.with_suffix(".json").write_text(json.dumps(info, indent=1) + "\n")
    return info


def export(net, out: Path) -> dict:
    import torch

    net.eval()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".onnx.tmp")
    torch.onnx.export(net, torch.zeros(1, 3, 64, 64), str(tmp), input_names=["image"], output_names=["logits"],
                      dynamic_axes={"image": {2: "height", 3: "width"}, "logits": {2: "height", 3: "width"}},
                      opset_version=17, dynamo=False)
    tmp.replace(out)
    return {"params": int(sum(p.numel() for p in net.parameters())), "bytes": out.stat().st_size}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--samples", type=int, default=1200)
    ap.add_argument("--steps", type=int, default=2500)
    ap.add_argument("--size-px", type=int, default=160)
    ap.add_argument("--crop-px", type=int, default=96)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, default=LEARNED_MODEL)
    a = ap.parse_args(argv)
    info = train(a.seed, a.samples, a.steps, a.size_px, a.crop_px, a.batch, a.threads, a.out)
    print(json.dumps(info))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
