"""Procedural, deterministic, tileable material textures for the synthetic world.

Each material is a square RGB tile of ``TILE_PX`` texels at ``TEXEL_M`` metres per texel (so it
repeats every ``TILE_PX * TEXEL_M`` metres), built from seeded value noise and the material's
structure (brick courses and mortar, plaster speckle, asphalt aggregate, grass, leaves, roof
tiles, panel cells ...). The renderer never evaluates noise per pixel: it gathers texels from a
precomputed mip pyramid (``TextureBank``), picking the level from the pixel's footprint, which
keeps rendering fast and free of aliasing. The same seed always gives the same bank.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

TILE_PX = 1024
TEXEL_M = 0.01
MIP_LEVELS = 7  # 1 cm ... 64 cm per texel

MATERIALS = (
    "brick", "plaster_warm", "plaster_grey", "roof_concrete", "roof_tiles", "asphalt", "grass",
    "leaves", "bark", "metal", "solar", "tank", "glass", "door", "ledge", "paving",
)
MATERIAL_ID = {name: i for i, name in enumerate(MATERIALS)}


def value_noise(rng: np.random.Generator, size_px: int, cell_px: int) -> np.ndarray:
    """Tileable value noise in [0, 1]: a random grid of ``size_px / cell_px`` cells, cubic-upsampled."""
    cells = max(2, size_px // max(1, cell_px))
    grid = rng.random((cells, cells)).astype(np.float32)
    pad = 3
    padded = np.pad(grid, pad, mode="wrap")
    scale = size_px / cells
    big = cv2.resize(padded, (round(padded.shape[1] * scale), round(padded.shape[0] * scale)),
                     interpolation=cv2.INTER_CUBIC)
    off = round(pad * scale)
    return np.clip(big[off:off + size_px, off:off + size_px], 0.0, 1.0)


def fractal_noise(rng: np.random.Generator, size_px: int, cells_px=(256, 64, 16, 4), gains=(0.5, 0.25, 0.15, 0.1)):
    """Sum of value-noise octaves (tileable), normalised to [0, 1]."""
    out = np.zeros((size_px, size_px), np.float32)
    for cell, gain in zip(cells_px, gains):
        out += gain * value_noise(rng, size_px, cell)
    out -= out.min()
    return out / max(float(out.max()), 1e-6)


def _tint(gray: np.ndarray, rgb) -> np.ndarray:
    return gray[..., None] * np.asarray(rgb, np.float32)[None, None, :]


def _speckle(rng, n):
    return rng.random((n, n)).astype(np.float32)


def _brick(rng, n):
    texel = TEXEL_M
    course_px = round(0.075 / texel)  # 6.5 cm brick + 1 cm mortar
    brick_px = round(0.23 / texel)
    yy, xx = np.mgrid[0:n, 0:n]
    row = yy // course_px
    shift = (row % 2) * (brick_px // 2)
    col = (xx + shift) // brick_px
    in_mortar = ((yy % course_px) < 1) | (((xx + shift) % brick_px) < 1)
    # one random colour per brick (hash of row, col), plus fine noise
    h = np.sin(row * 12.9898 + col * 78.233 + rng.random() * 100) * 43758.5453
    per_brick = (h - np.floor(h)).astype(np.float32)
    fine = fractal_noise(rng, n, (32, 8, 2), (0.3, 0.4, 0.3))
    base = np.stack([0.55 + 0.25 * per_brick, 0.27 + 0.12 * per_brick, 0.20 + 0.08 * per_brick], -1)
    col_rgb = base * (0.75 + 0.45 * fine[..., None])
    mortar = _tint(0.65 + 0.2 * fine, (0.85, 0.83, 0.78))
    return np.where(in_mortar[..., None], mortar, col_rgb)


def _weathering(rng, n) -> np.ndarray:
    """Brightness changes of an old wall or slab: grain, small and large blotches, hairline cracks."""
    grain = 0.10 * (_speckle(rng, n) - 0.5)
    small = -0.16 * np.clip((value_noise(rng, n, 5) - 0.68) * 6.0, 0, 1)
    pits = 0.12 * np.clip((value_noise(rng, n, 3) - 0.75) * 6.0, 0, 1)
    large = -0.12 * np.clip((value_noise(rng, n, 24) - 0.62) * 5.0, 0, 1)
    cracks = -0.30 * (np.abs(value_noise(rng, n, 70) - 0.5) < 0.006)
    return grain + small + pits + large + cracks


def _plaster(rng, n, rgb):
    g = fractal_noise(rng, n, (512, 128, 32, 8, 2), (0.35, 0.25, 0.15, 0.15, 0.1))
    stains = value_noise(rng, n, 200)
    gray = 0.72 + 0.25 * g - 0.15 * np.clip(stains - 0.6, 0, 1) * 2.5 + _weathering(rng, n)
    return _tint(gray, rgb)


def _roof_concrete(rng, n):
    g = fractal_noise(rng, n, (400, 100, 25, 6, 2), (0.3, 0.25, 0.2, 0.15, 0.1))
    cracks = value_noise(rng, n, 40)
    gray = 0.58 + 0.3 * g - 0.25 * (np.abs(cracks - 0.5) < 0.01) + _weathering(rng, n)
    return _tint(gray, (0.78, 0.76, 0.72))


def _roof_tiles(rng, n):
    yy, xx = np.mgrid[0:n, 0:n]
    row_px, col_px = round(0.32 / TEXEL_M), round(0.25 / TEXEL_M)
    row = yy // row_px
    col = (xx + (row % 2) * col_px // 2) // col_px
    h = np.sin(row * 19.19 + col * 47.11 + rng.random() * 10) * 24634.63
    per_tile = (h - np.floor(h)).astype(np.float32)
    edge = (yy % row_px) / row_px
    g = fractal_noise(rng, n, (64, 16, 4), (0.4, 0.35, 0.25))
    shade = (0.55 + 0.45 * edge) * (0.8 + 0.3 * per_tile) * (0.8 + 0.3 * g)
    return np.stack([0.62 * shade, 0.30 * shade, 0.22 * shade], -1)


def _asphalt(rng, n):
    g = fractal_noise(rng, n, (300, 60, 8, 2, 1), (0.2, 0.2, 0.2, 0.2, 0.2))
    stones = (_speckle(rng, n) > 0.96).astype(np.float32)
    gray = 0.25 + 0.25 * g + 0.25 * stones
    return _tint(gray, (0.95, 0.95, 1.0))


def _grass(rng, n):
    g = fractal_noise(rng, n, (300, 80, 12, 3, 1), (0.25, 0.2, 0.2, 0.2, 0.15))
    dry = value_noise(rng, n, 150)
    r = 0.20 + 0.25 * dry
    return np.stack([r, 0.42 + 0.1 * dry, 0.14 + 0.05 * dry], -1) * (0.55 + 0.6 * g)[..., None]


def _leaves(rng, n):
    g = fractal_noise(rng, n, (40, 12, 4, 2), (0.35, 0.3, 0.2, 0.15))
    holes = value_noise(rng, n, 10)
    gray = 0.35 + 0.75 * g - 0.35 * (holes > 0.72)
    hue = value_noise(rng, n, 100)
    return np.stack([0.12 + 0.12 * hue, 0.38 + 0.05 * hue, np.full_like(hue, 0.10)], -1) * gray[..., None]


def _bark(rng, n):
    g = fractal_noise(rng, n, (64, 8, 2), (0.4, 0.4, 0.2))
    return _tint(0.5 + 0.5 * g, (0.40, 0.30, 0.22))


def _metal(rng, n):
    yy, _ = np.mgrid[0:n, 0:n]
    fins = ((yy % 4) < 1).astype(np.float32)
    g = fractal_noise(rng, n, (200, 30, 4), (0.4, 0.3, 0.3))
    return _tint(0.70 + 0.25 * g - 0.2 * fins, (0.86, 0.87, 0.88))


def _solar(rng, n):
    yy, xx = np.mgrid[0:n, 0:n]
    cell = round(0.16 / TEXEL_M)
    grid = ((yy % cell) < 1) | ((xx % cell) < 1)
    g = fractal_noise(rng, n, (100, 10, 2), (0.4, 0.3, 0.3))
    base = _tint(0.6 + 0.4 * g, (0.10, 0.16, 0.32))
    return np.where(grid[..., None], np.float32(0.75), base)


def _tank(rng, n):
    g = fractal_noise(rng, n, (128, 16, 2), (0.5, 0.3, 0.2))
    return _tint(0.5 + 0.5 * g, (0.18, 0.18, 0.2))


def _glass(rng, n):
    g = fractal_noise(rng, n, (300, 60, 10), (0.5, 0.3, 0.2))
    return _tint(0.35 + 0.6 * g, (0.30, 0.38, 0.45))


def _door(rng, n):
    _, xx = np.mgrid[0:n, 0:n]
    grain = value_noise(rng, n, 3)
    planks = ((xx % round(0.12 / TEXEL_M)) < 1).astype(np.float32)
    g = fractal_noise(rng, n, (100, 20), (0.5, 0.5))
    return _tint((0.6 + 0.3 * g + 0.15 * grain) * (1 - 0.4 * planks), (0.45, 0.28, 0.15))


def _ledge(rng, n):
    g = fractal_noise(rng, n, (100, 20, 3), (0.4, 0.3, 0.3))
    return _tint(0.75 + 0.25 * g, (0.82, 0.82, 0.80))


def _paving(rng, n):
    yy, xx = np.mgrid[0:n, 0:n]
    slab = round(0.4 / TEXEL_M)
    joint = ((yy % slab) < 2) | ((xx % slab) < 2)
    h = np.sin((yy // slab) * 7.7 + (xx // slab) * 3.3 + rng.random()) * 9631.17
    per = (h - np.floor(h)).astype(np.float32)
    g = fractal_noise(rng, n, (64, 8, 2), (0.4, 0.3, 0.3))
    gray = (0.55 + 0.2 * per) * (0.8 + 0.3 * g) * np.where(joint, 0.6, 1.0)
    return _tint(gray, (0.80, 0.76, 0.70))


_MAKERS = {
    "brick": _brick,
    "plaster_warm": lambda r, n: _plaster(r, n, (0.92, 0.84, 0.68)),
    "plaster_grey": lambda r, n: _plaster(r, n, (0.80, 0.80, 0.78)),
    "roof_concrete": _roof_concrete, "roof_tiles": _roof_tiles, "asphalt": _asphalt, "grass": _grass,
    "leaves": _leaves, "bark": _bark, "metal": _metal, "solar": _solar, "tank": _tank, "glass": _glass,
    "door": _door, "ledge": _ledge, "paving": _paving,
}


def material_tile(name: str, seed: int = 0, size_px: int = TILE_PX) -> np.ndarray:
    """One material's tile, float32 RGB in [0, 1], shape (size_px, size_px, 3); deterministic."""
    rng = np.random.default_rng([seed, MATERIAL_ID[name]])
    return np.clip(_MAKERS[name](rng, size_px).astype(np.float32), 0.0, 1.0)


@dataclass(frozen=True)
class TextureBank:
    """All material tiles as one flat mip pyramid, for vectorised texel gathers.

    ``texels`` has shape (n_materials, level_texels_total, 4) uint8 (RGB and a zero pad); level ``l`` of a material
    is a ``(TILE_PX >> l)`` square starting at ``level_offset[l]``. ``variation`` is a
    low-frequency tileable field (``variation_m`` metres per texel) that breaks the tiling.
    """

    texels: np.ndarray
    level_offset: np.ndarray
    level_size: np.ndarray
    variation: np.ndarray
    variation_m: float
    tile_px: int
    texel_m: float
    detail: np.ndarray  # fine grain (around 1.0) blended in close up, where a pixel is under a texel
    detail_m: float

    def __post_init__(self):
        # one packed uint32 per texel (RGBA) and per-(material, level) bases: a sample is one gather
        n_mat, total, _ = self.texels.shape
        object.__setattr__(self, "_packed", np.ascontiguousarray(self.texels).reshape(-1).view(np.uint32))
        bases = (np.arange(n_mat)[:, None] * total + self.level_offset[None, :]).astype(np.int64)
        object.__setattr__(self, "_bases", bases)
        inv = (1.0 / (self.texel_m * (1 << np.arange(len(self.level_size))))).astype(np.float32)
        object.__setattr__(self, "_inv_texel", inv)

    def sample(self, material: np.ndarray, u_m: np.ndarray, v_m: np.ndarray, footprint_m: np.ndarray) -> np.ndarray:
        """RGB float32 (N, 3), 0-255, of ``material`` at surface coordinates (u, v) in metres,
        filtered to a pixel footprint of ``footprint_m`` metres: the mip level's nearest texel,
        or bilinear between the finest texels where a pixel is smaller than one (close up)."""
        ratio = footprint_m * np.float32(1.0 / self.texel_m)
        level = np.minimum(np.log2(np.maximum(ratio, np.float32(1.0))).astype(np.int32), len(self.level_size) - 1)
        inv = self._inv_texel[level]
        size = self.level_size[level]
        period = np.float32(self.tile_px * self.texel_m * 512)  # a whole number of tiles keeps u positive
        iu = ((u_m + period) * inv).astype(np.int64) & (size - 1)
        iv = ((v_m + period) * inv).astype(np.int64) & (size - 1)
        flat = self._bases[material, level] + iv * size + iu
        out = self._packed[flat].view(np.uint8).reshape(-1, 4)[:, :3].astype(np.float32)
        close = np.flatnonzero(ratio < 1.0)
        if len(close):
            out[close] = self._bilinear(material[close], u_m[close], v_m[close], period)
        return out

    def _bilinear(self, material, u_m, v_m, period):
        n = self.tile_px
        x = (u_m + period) * self._inv_texel[0] - np.float32(0.5)
        y = (v_m + period) * self._inv_texel[0] - np.float32(0.5)
        x0, y0 = np.floor(x), np.floor(y)
        fx, fy = (x - x0)[:, None], (y - y0)[:, None]
        i0, j0 = x0.astype(np.int64) & (n - 1), y0.astype(np.int64) & (n - 1)
        i1, j1 = (i0 + 1) & (n - 1), (j0 + 1) & (n - 1)
        base = self._bases[material, 0]

        def texel(i, j):
            return self._packed[base + j * n + i].view(np.uint8).reshape(-1, 4)[:, :3].astype(np.float32)

        top = texel(i0, j0) * (1 - fx) + texel(i1, j0) * fx
        bottom = texel(i0, j1) * (1 - fx) + texel(i1, j1) * fx
        return top * (1 - fy) + bottom * fy

    def detail_at(self, u_m: np.ndarray, v_m: np.ndarray, footprint_m: np.ndarray) -> np.ndarray:
        """Brightness factor of the fine grain: 1 at a texel per pixel or more, the full grain
        as the pixel shrinks towards nothing (a wall seen from a metre away)."""
        n = self.detail.shape[0]
        inv = np.float32(1.0 / self.detail_m)
        period = np.float32(n * self.detail_m * 4096)
        iu = ((u_m + period) * inv).astype(np.int64) & (n - 1)
        iv = ((v_m + period) * inv).astype(np.int64) & (n - 1)
        weight = np.clip(np.float32(1.0) - footprint_m * np.float32(1.0 / self.texel_m), 0.0, 1.0)
        return np.float32(1.0) + (self.detail.reshape(-1)[iv * n + iu] - np.float32(1.0)) * weight

    def variation_at(self, u_m: np.ndarray, v_m: np.ndarray) -> np.ndarray:
        """Low-frequency brightness factor around 1.0 at (u, v) metres."""
        n = self.variation.shape[0]
        inv = np.float32(1.0 / self.variation_m)
        period = np.float32(n * self.variation_m * 64)
        iu = ((u_m + period) * inv).astype(np.int64) & (n - 1)
        iv = ((v_m + period) * inv).astype(np.int64) & (n - 1)
        return self.variation.reshape(-1)[iv * n + iu]


@functools.lru_cache(maxsize=4)
def texture_bank(seed: int = 0, tile_px: int = TILE_PX) -> TextureBank:
    """The bank of every material for ``seed`` (cached: built once per process and seed)."""
    sizes = [tile_px >> level for level in range(MIP_LEVELS)]
    offsets = np.cumsum([0] + [s * s for s in sizes[:-1]])
    total = int(offsets[-1] + sizes[-1] ** 2)
    texels = np.zeros((len(MATERIALS), total, 4), np.uint8)
    for m, name in enumerate(MATERIALS):
        img = material_tile(name, seed, tile_px)
        for level, s in enumerate(sizes):
            if level:
                img = cv2.resize(img, (s, s), interpolation=cv2.INTER_AREA)
            texels[m, offsets[level]:offsets[level] + s * s, :3] = np.round(img.reshape(-1, 3) * 255).astype(np.uint8)
    rng = np.random.default_rng([seed, 999])
    var = 0.8 + 0.4 * fractal_noise(rng, 1024, (256, 64, 16), (0.5, 0.3, 0.2))
    detail = 0.85 + 0.3 * fractal_noise(rng, 512, (6, 2), (0.6, 0.4))
    return TextureBank(texels=texels, level_offset=offsets.astype(np.int64), level_size=np.array(sizes, np.int64),
                       variation=var.astype(np.float32), variation_m=0.125, tile_px=tile_px, texel_m=TEXEL_M,
                       detail=detail.astype(np.float32), detail_m=0.002)


def facade_layout(u_m, v_m, length_m, bay_m, floor_m, top_m, door_bay, key):
    """Windows, doors and ledges on facades: per sample, the material that replaces the wall's
    own (-1: the wall) and a brightness factor. ``u_m`` runs along the facade from its start,
    ``v_m`` up from the ground; the other arguments are per-sample facade parameters."""
    bay_i = np.floor(u_m / bay_m)
    lu = u_m - bay_i * bay_m - 0.5 * bay_m
    floor_i = np.floor(v_m / floor_m)
    lv = v_m - floor_i * floor_m
    mat = np.full(u_m.shape, -1, np.int16)
    shade = np.ones(u_m.shape, np.float32)
    half_w = np.minimum(0.7, 0.25 * bay_m)
    sill, win_h = 0.9, 1.4
    room = (floor_i * floor_m + sill + win_h < top_m - 0.25) & (length_m >= 1.5)
    ax = np.abs(lu)
    in_x = ax < half_w
    in_y = (lv > sill) & (lv < sill + win_h)
    window = in_x & in_y & room
    h = np.sin(bay_i.astype(np.float64) * 12.9898 + floor_i.astype(np.float64) * 78.233
               + np.asarray(key, np.float64) * 437.1) * 43758.5453
    h = (h - np.floor(h)).astype(np.float32)
    frame = window & ((ax > half_w - 0.07) | (lv < sill + 0.07) | (lv > sill + win_h - 0.07) | (ax < 0.035))
    mat[window] = MATERIAL_ID["glass"]
    shade[window] = (0.55 + 0.8 * h)[window]
    shutter = window & (h < 0.12)
    mat[shutter] = MATERIAL_ID["door"]
    mat[frame] = MATERIAL_ID["ledge"]
    shade[frame] = 1.0
    sill_band = (ax < half_w + 0.1) & (lv > sill - 0.1) & (lv <= sill) & room
    mat[sill_band] = MATERIAL_ID["ledge"]
    shade[sill_band] = 0.9
    door = (floor_i == 0) & (bay_i == door_bay) & (ax < 0.55) & (lv < 2.2)
    door_frame = door & ((ax > 0.48) | (lv > 2.13))
    mat[door] = MATERIAL_ID["door"]
    shade[door] = 1.0
    mat[door_frame] = MATERIAL_ID["ledge"]
    ledge = (((lv < 0.15) & (floor_i >= 1)) | (v_m > top_m - 0.3)) & (v_m <= top_m)  # not on a gable
    mat[ledge] = MATERIAL_ID["ledge"]
    shade[ledge] = 0.95
    plinth = v_m < 0.35
    mat[plinth] = MATERIAL_ID["ledge"]
    shade[plinth] = 0.6
    return mat, shade
