"""The classical roof segmenter: no weights, the image decides.

``prior`` (the site footprint projected into the frame) seeds and bounds the search: its eroded
core is certain roof, a band of ``margin`` around its outline is undecided, the rest is certain
background; the colour models start from the certain zones only. Without a prior the roof is
the one nearest the image centre: the middle half of the image is undecided, the rest certain
background, and a seed flood-filled from the centre of the mean-shift smoothed image (the
tolerance widened until the region is a plausible roof, but not past a widening that grows it
more than 2.5 times at once: that one leaked into paving or shadow of the roof's colour) is
certain roof. In both cases GrabCut
(colour models plus an edge-sensitive graph cut) decides every undecided pixel; vegetation
(ExGR) is certain background; edges are then refined at full resolution (``refine_edges``). The result is a probability: 1 certain roof, 0.75 roof by GrabCut, 0.25
background by GrabCut, 0 certain background, so that averaging over test-time augmentations
and thresholding at 0.5 is a vote.
"""

from __future__ import annotations

import cv2
import numpy as np

from uvrsab_gcs.image_masks import component_at, fill_holes, vegetation_mask


def _disc(radius_px: int) -> np.ndarray:
    r = max(1, int(radius_px))
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


def fill_small_holes(mask: np.ndarray, max_frac: float = 1.0) -> np.ndarray:
    """Holes of a boolean mask smaller than ``max_frac`` of the mask's own area filled."""
    return fill_holes(mask, max_frac * float(np.count_nonzero(mask)))


def centre_seed(image_bgr: np.ndarray, veg: np.ndarray, min_frac: float = 0.01, max_frac: float = 0.45,
                target_frac: float = 0.04, max_jump: float = 2.5) -> np.ndarray:
    """A first guess of the roof at the image centre: flood fill of the smoothed image from a
    few seeds near the centre, the tolerance widened until the region is ``target_frac`` of the
    image; a widening that grows the region more than ``max_jump`` times at once (0: no limit)
    has leaked past the roof's edge into paving or shadow of its colour: the previous one is kept."""
    h, w = image_bgr.shape[:2]
    smooth = cv2.pyrMeanShiftFiltering(image_bgr, 8, 18, maxLevel=1)
    lab = cv2.cvtColor(smooth, cv2.COLOR_BGR2LAB)
    cx, cy = w // 2, h // 2
    step = max(2, min(h, w) // 40)
    seeds = [(cx, cy)] + [(cx + dx * step, cy + dy * step) for dx in (-1, 1) for dy in (-1, 1)]
    best = None
    for tol in (6, 9, 12, 16, 20):
        region = np.zeros((h, w), bool)
        for sx, sy in seeds:
            if veg[sy, sx] or region[sy, sx]:
                continue
            ff = np.zeros((h + 2, w + 2), np.uint8)
            cv2.floodFill(lab, ff, (sx, sy), 0, (tol,) * 3, (tol,) * 3,
                          flags=4 | cv2.FLOODFILL_MASK_ONLY | cv2.FLOODFILL_FIXED_RANGE | (1 << 8))
            grown = ff[1:-1, 1:-1] > 0
            if grown.mean() < max_frac:
                region |= grown
        frac = region.mean()
        if frac > max_frac:
            break
        if max_jump > 0 and best is not None and best.mean() >= min_frac / 4 and frac > max_jump * best.mean():
            break
        best = region
        if frac >= target_frac:
            break
    if best is None or best.mean() < min_frac / 4:
        best = np.zeros((h, w), bool)
        r = max(2, min(h, w) // 12)
        best[cy - r:cy + r, cx - r:cx + r] = True
    best = cv2.morphologyEx(best.astype(np.uint8), cv2.MORPH_CLOSE, _disc(max(2, min(h, w) // 60))) > 0
    best = component_at(best & ~veg, point_xy=(cx, cy)) if (best & ~veg).any() else best
    return fill_small_holes(best)


def grabcut_probability(image_bgr: np.ndarray, prior: np.ndarray, margin_px: float, iterations: int = 4,
                        veg: np.ndarray | None = None, sure_fg_px: float | None = None,
                        band_starts_background: bool = True, border_px: float | None = None) -> np.ndarray:
    """GrabCut seeded by ``prior``: eroded core certain roof, ``margin_px`` around the outline
    undecided, the rest (and vegetation) certain background. Returns the probability map.
    GrabCut runs on the undecided zone's box plus ``border_px`` of certain background (the
    background's colour model; default twice the margin)."""
    prior = prior.astype(np.uint8)
    m = max(1, int(round(margin_px)))
    inner = cv2.erode(prior, _disc(int(round(sure_fg_px if sure_fg_px is not None else m))))
    outer = cv2.dilate(prior, _disc(m))
    gc = np.full(prior.shape, cv2.GC_BGD, np.uint8)
    gc[outer > 0] = cv2.GC_PR_BGD
    if band_starts_background:
        # the colour models start from the certain zones only: the roof model never learns the
        # facade or ground that a shifted footprint puts inside the prior
        gc[inner > 0] = cv2.GC_FGD
    else:
        gc[prior > 0] = cv2.GC_PR_FGD
        gc[inner > 0] = cv2.GC_FGD
    if veg is not None:
        gc[veg & (inner == 0)] = cv2.GC_BGD
    if not (gc == cv2.GC_FGD).any():  # a thin prior: keep its skeleton-ish centre certain
        ys, xs = np.nonzero(prior)
        if len(ys) == 0:
            return np.zeros(prior.shape, np.float32)
        gc[int(np.median(ys)), int(np.median(xs))] = cv2.GC_FGD
    # GrabCut only over the undecided zone's bounding box (plus a border of certain background)
    pad = 2 * m + 4 if border_px is None else int(round(border_px))
    return _grabcut(image_bgr, gc, iterations, pad_px=pad)


def centre_probability(small: np.ndarray, veg: np.ndarray, margin_frac: float, iterations: int = 3,
                       seed_px: int = 200, rect_frac: float = 0.5, first_px: int = 400) -> np.ndarray:
    """The roof nearest the centre, without a site: GrabCut in the middle ``rect_frac`` of the image
    (the roof is centred and smaller than that), with a flood-filled seed at the centre (found on
    an image of ``seed_px``) as certain roof and vegetation as certain background; then a second
    GrabCut seeded by the first one's centre roof, with a band of ``margin_frac`` of its size.
    ``iterations``: of each GrabCut (3: the mask has settled by then; the 5 and 4 of before took 30 %
    more time for a lower RID IoU)."""
    sh, sw = small.shape[:2]
    k = min(1.0, seed_px / max(sh, sw))
    tiny = cv2.resize(small, (max(1, round(sw * k)), max(1, round(sh * k))), interpolation=cv2.INTER_AREA) if k < 1 else small
    seed = centre_seed(tiny, vegetation_mask(tiny))
    # the first, coarse pass on an image of at most first_px
    k = min(1.0, first_px / max(sh, sw))
    tiny = cv2.resize(small, (max(1, round(sw * k)), max(1, round(sh * k))), interpolation=cv2.INTER_AREA) if k < 1 else small
    veg_tiny = vegetation_mask(tiny)
    th, tw = tiny.shape[:2]
    seed = cv2.resize(seed.astype(np.uint8), (tw, th), interpolation=cv2.INTER_NEAREST) > 0
    gc = np.full((th, tw), cv2.GC_BGD, np.uint8)
    f = (1.0 - rect_frac) / 2
    gc[int(th * f):int(th * (1 - f)), int(tw * f):int(tw * (1 - f))] = cv2.GC_PR_FGD
    core = cv2.erode(seed.astype(np.uint8), _disc(1)) > 0
    gc[core] = cv2.GC_FGD
    gc[veg_tiny & ~core] = cv2.GC_BGD
    first = _grabcut(tiny, gc, iterations)
    if k < 1:
        first = cv2.resize(first, (sw, sh), interpolation=cv2.INTER_NEAREST)
    # a second pass around the first roof, its colour models from the certain zones only (as with
    # a site prior): the window's other colours no longer sit in the roof's model
    roof = component_at(first >= 0.5, point_xy=((sw - 1) / 2, (sh - 1) / 2))
    if not roof.any():
        return first
    roof = fill_small_holes(roof)
    # a border of certain background as wide as the band (twice that, as with a site prior, took
    # 10 % more time here for no better RID IoU)
    m = max(3.0, margin_frac * float(np.sqrt(roof.sum())))
    return grabcut_probability(small, roof, m, iterations, veg, border_px=max(1, int(round(m))) + 4)


def _grabcut(image_bgr: np.ndarray, gc: np.ndarray, iterations: int, pad_px: int = 8) -> np.ndarray:
    """GrabCut from an initial label mask, over the bounding box of the undecided zone only
    (``pad_px`` wider); the labels mapped to a probability (1, 0.75, 0.25, 0)."""
    ys, xs = np.nonzero(gc != cv2.GC_BGD)
    out = np.zeros(gc.shape, np.float32)
    if len(ys) == 0:
        return out
    pad = pad_px
    y0, y1 = max(0, ys.min() - pad), min(gc.shape[0], ys.max() + pad + 1)
    x0, x1 = max(0, xs.min() - pad), min(gc.shape[1], xs.max() + pad + 1)
    sub = np.ascontiguousarray(gc[y0:y1, x0:x1])
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    if (sub == cv2.GC_BGD).any() or (sub == cv2.GC_PR_BGD).any():
        try:
            cv2.setRNGSeed(0)  # GrabCut's k-means draws from OpenCV's global RNG: the same frame, the same mask
            cv2.grabCut(np.ascontiguousarray(image_bgr[y0:y1, x0:x1]), sub, None, bgd, fgd, iterations,
                        cv2.GC_INIT_WITH_MASK)
        except cv2.error:
            pass  # degenerate colour models (a flat image): keep the seeds as they are
    lut = np.zeros(4, np.float32)
    lut[cv2.GC_FGD], lut[cv2.GC_PR_FGD], lut[cv2.GC_PR_BGD], lut[cv2.GC_BGD] = 1.0, 0.75, 0.25, 0.0
    out[y0:y1, x0:x1] = lut[sub]
    return out


def refine_edges(image_bgr: np.ndarray, prob: np.ndarray, band_px: int = 3, min_contrast: float = 12.0) -> np.ndarray:
    """Sub-pixel edges at full resolution: in a band around the 0.5 contour each pixel's
    probability is where its colour lies between the local roof colour and the local background
    colour (a linear matting of the mixed edge pixels); pixels where the two are alike keep theirs."""
    m = (prob >= 0.5).astype(np.uint8)
    if not m.any():
        return prob
    k = _disc(band_px + 1)
    inner = cv2.erode(m, k).astype(np.float32)
    outer = (1 - cv2.dilate(m, k)).astype(np.float32)
    band = (cv2.dilate(m, _disc(band_px)) - cv2.erode(m, _disc(band_px))) > 0
    if not band.any():
        return prob
    ys, xs = np.nonzero(band)
    pad = 6 * band_px + 4
    y0, y1 = max(0, ys.min() - pad), min(m.shape[0], ys.max() + pad + 1)
    x0, x1 = max(0, xs.min() - pad), min(m.shape[1], xs.max() + pad + 1)
    img = image_bgr[y0:y1, x0:x1].astype(np.float32)
    win = (6 * band_px + 1,) * 2

    def local_mean(weight):
        wsum = cv2.boxFilter(weight, -1, win, normalize=False)
        acc = cv2.boxFilter(img * weight[..., None], -1, win, normalize=False)
        return acc / np.maximum(wsum, 1e-6)[..., None], wsum

    fg, nf = local_mean(inner[y0:y1, x0:x1])
    bg, nb = local_mean(outer[y0:y1, x0:x1])
    d = fg - bg
    dd = (d * d).sum(-1)
    alpha = np.clip(((img - bg) * d).sum(-1) / np.maximum(dd, 1e-6), 0.0, 1.0)
    ok = band[y0:y1, x0:x1] & (dd > min_contrast ** 2) & (nf > 3) & (nb > 3)
    out = prob.copy()
    sub = out[y0:y1, x0:x1]
    sub[ok] = alpha[ok]
    return out


def classical_probability(image_bgr: np.ndarray, prior: np.ndarray | None = None, work_px: int = 640,
                          margin_frac: float = 0.15, iterations: int = 4, seed_px: int = 200,
                          exclude: np.ndarray | None = None, refine: bool = True,
                          margin_px: float | None = None, centre_iterations: int = 3) -> np.ndarray:
    """Roof probability (float32, the image's size) from the classical segmenter (module docstring).
    ``exclude``: certain background (e.g. the other buildings' footprints, eroded). ``margin_px``:
    how far (full-resolution pixels) the prior may be off (default ``margin_frac`` of its size).
    ``iterations``: GrabCut's with a prior; ``centre_iterations``: each of the two passes' without."""
    h, w = image_bgr.shape[:2]
    scale = min(1.0, work_px / max(h, w))
    small = cv2.resize(image_bgr, (max(1, round(w * scale)), max(1, round(h * scale))),
                       interpolation=cv2.INTER_AREA) if scale < 1 else image_bgr
    if float(image_bgr[::2, ::2].std()) < 2.0:  # a flat image: nothing to find (every other pixel tells)
        return np.zeros((h, w), np.float32)
    sh, sw = small.shape[:2]
    veg = vegetation_mask(small)
    if exclude is not None and np.asarray(exclude).any():
        veg = veg | (cv2.resize(np.asarray(exclude).astype(np.uint8), (sw, sh), interpolation=cv2.INTER_NEAREST) > 0)
    if prior is not None and np.asarray(prior).any():
        p = cv2.resize(np.asarray(prior).astype(np.uint8), (sw, sh), interpolation=cv2.INTER_NEAREST) > 0
        veg_bg = veg & ~cv2.erode(p.astype(np.uint8), _disc(2)).astype(bool)
        margin = max(3.0, margin_frac * float(np.sqrt(max(p.sum(), 1))) if margin_px is None else margin_px * scale)
        prob = grabcut_probability(small, p, margin, iterations, veg_bg)
    else:
        prob = centre_probability(small, veg, margin_frac, centre_iterations, seed_px)
    if scale < 1:
        prob = cv2.resize(prob, (w, h), interpolation=cv2.INTER_LINEAR)
    if refine:
        prob = refine_edges(image_bgr, prob, band_px=max(2, int(round(1.5 / scale))))
    return prob
