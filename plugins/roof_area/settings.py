"""The roof_area stage's settings (units in the names; bounds and help for the CLI and the TUI)."""

from __future__ import annotations

from dataclasses import dataclass

from uvrsab_gcs.settings_fields import setting


@dataclass
class RoofAreaSettings:
    method: str = setting("auto", "auto (the formula near nadir, else perspective), formula (C (D/f)^2) or "
                          "perspective (back-projection onto the roof plane)",
                          choices=("auto", "formula", "perspective"))
    nadir_tolerance_deg: float = setting(3.0, "auto: the formula within this of straight down", "°",
                                         minimum=0.0, maximum=45.0)
    border_px: int = setting(2, "a mask within this many pixels of the frame edge touches the border", "px",
                             minimum=1, maximum=100)
    min_pair_baseline_m: float = setting(2.0, "parallax pairs: at least this far apart (and 8 % of the altitude)",
                                         "m", minimum=0.0, maximum=500.0)
    max_pairs: int = setting(24, "most parallax pairs measured", minimum=1, maximum=10000)
    pair_partners: int = setting(2, "parallax partners per frame (the median over all pairs is the roof height)",
                                 minimum=1, maximum=100)
    # parallax pairs: plane (the ground's homography takes out the rotation; the baseline from the
    # log), image (relative pose from the essential matrix) or log (the log's poses)
    relative_pose: str = setting("plane", "parallax pairs' relative pose: plane (the ground's homography, the "
                                 "baseline from the log), image (essential matrix) or log (the log's poses)",
                                 choices=("plane", "image", "log"))
    baseline_smoothing_s: float = setting(4.0, "parallax baselines from the positions smoothed over this (0: raw)",
                                          "s", minimum=0.0, maximum=600.0)
    simplify_m: float | None = setting(None, "plan polygon simplification tolerance (none: 1.5 % of its size)", "m",
                                       minimum=0.0, maximum=50.0)
    # the regular outline (see regular): notches and bumps narrower than this are below the roof
    # mask's uncertainty and go; the plan shape is read from it
    regular_notch_m: float = setting(2.0, "regular outline: notches and bumps narrower than this go (below the roof "
                                     "mask's uncertainty; 0: no regular outline)", "m", minimum=0.0, maximum=10.0)
    use_sfm: bool = setting(True, "the roof plane from sfm/points.ply when the sfm stage ran")
    fuse_with_sfm: bool = setting(True, "with the sfm centres, the area from all the frames' masks voted on the roof "
                                  "plane, also where frames hold the whole roof (else their median C (D/f)^2)")
    sfm_centres: bool = setting(True, "the frames' camera centres from the sfm stage's registered cameras (with "
                                "the log's attitude) when the roof plane is the sfm cloud's; else the log's positions")
    # the masks' height check (see height_mask): pixels near the outline that partner frames see
    # below the roof's measured height (paving, a facade) leave the mask
    height_check: bool = setting(True, "mask pixels near the outline that partner frames see below the roof's "
                                 "height (paving, a facade) leave the mask")
    height_check_baselines: tuple[float, ...] = setting((0.1, 0.15, 0.2), "height check: partner baselines, "
                                                        "shares of the height", "fraction", minimum=0.01,
                                                        maximum=2.0)
    height_check_band_frac: float = setting(0.1, "height check: how far inside the outline it looks, share of the "
                                            "roof's size", "fraction", minimum=0.0, maximum=1.0)
    height_check_max_removed: float = setting(0.35, "a height check that would remove more than this share of a "
                                              "mask is not trusted", "fraction", minimum=0.0, maximum=1.0)
    # perspective: each outline vertex back-projected onto its own height, measured against the
    # height check's partner frames (a gable's ends rise to the ridge above the eaves' plane)
    outline_heights: bool = setting(True, "perspective: each outline vertex back-projected onto its own measured "
                                    "height (a gable's ends rise to the ridge)")
