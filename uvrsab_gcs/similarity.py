"""The closed-form similarity between two point sets (Umeyama 1991), in any dimension: the sfm
stage places a model's camera centres on the log's positions (3-D), the stitch stage a mosaic's
frame centres on the GPS track (2-D)."""

from __future__ import annotations

import numpy as np


def umeyama(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None) -> tuple[float, np.ndarray, np.ndarray]:
    """(s, R, t) minimising sum w_i |s R src_i + t - dst_i|^2, R a rotation (no reflection)."""
    src, dst = np.asarray(src, float), np.asarray(dst, float)
    w = np.ones(len(src)) if weights is None else np.asarray(weights, float)
    w = w / w.sum()
    mu_s, mu_d = w @ src, w @ dst
    xs, xd = src - mu_s, dst - mu_d
    cov = (xd * w[:, None]).T @ xs
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(src.shape[1])
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[-1, -1] = -1.0
    R = U @ S @ Vt
    var_s = float(w @ (xs ** 2).sum(axis=1))
    s = float(np.trace(np.diag(D) @ S) / var_s) if var_s > 0 else 1.0
    t = mu_d - s * R @ mu_s
    return s, R, t


def apply_similarity(s: float, R: np.ndarray, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``s R x + t`` for each row of ``x``."""
    return s * np.asarray(x, float) @ R.T + t


def similarity_matrix(s: float, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The d x (d + 1) matrix ``[s R | t]``."""
    return np.hstack([s * R, np.asarray(t, float)[:, None]])
