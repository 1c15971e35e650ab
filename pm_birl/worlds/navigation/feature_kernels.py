"""The numba kernels of the navigation features: rates of poses, and their time integral.

:func:`~pm_birl.worlds.navigation.features.compute_rates` calls :func:`rates_kernel`, one
compiled pass over poses, people and features (feature ``c`` is
``ALL_FEATURE_NAMES[c]``, the formulas of :mod:`~pm_birl.worlds.navigation.features`);
:func:`trapezoid` integrates rates over time along each path.
"""

from __future__ import annotations

import numba
import numpy as np

import pm_birl._numba_cache  # noqa: F401  (numba's cache folder for these kernels)

__all__ = ["rates_kernel", "trapezoid"]


@numba.njit(cache=True, nogil=True)
def rates_kernel(
    poses, codes, goal, pos, head, speed, rel, regions, dirs, sf, ss, sr, k, rsig, drad, wd, wl, ww
):  # pragma: no cover - compiled
    n_b, n_t = poses.shape[0], poses.shape[1]
    n_f = codes.shape[0]
    n_p = pos.shape[1]
    n_r = rel.shape[0]
    n_fl = regions.shape[0]
    per_instant = pos.shape[0] > 1
    out = np.zeros((n_b, n_t, n_f))
    inv_ss2 = 1.0 / (ss * ss)
    inv_sr2 = 1.0 / (sr * sr)
    inv_rsig2 = 1.0 / (2.0 * rsig * rsig)
    drad2 = drad * drad
    cos_h = np.cos(head)
    sin_h = np.sin(head)
    front = sf * (1.0 + k * speed)
    inv_f2 = 1.0 / (front * front)
    inv_wl2 = 1.0 / (wl * wl)
    inv_ww2 = 1.0 / (ww * ww)
    # how much each person walks toward the goal (0 standing or at the goal)
    toward = np.zeros(head.shape)
    for q0 in range(pos.shape[0]):
        for i in range(n_p):
            gx = goal[0] - pos[q0, i, 0]
            gy = goal[1] - pos[q0, i, 1]
            if speed[q0, i] > 0.0 and gx * gx + gy * gy > 1e-18:
                toward[q0, i] = max(0.0, np.cos(head[q0, i] - np.arctan2(gy, gx)))
    for t in range(n_t):
        q = t if per_instant else 0
        for b in range(n_b):
            x = poses[b, t, 0]
            y = poses[b, t, 1]
            th = poses[b, t, 2]
            for f in range(n_f):
                c = codes[f]
                val = 0.0
                if c == 0:  # relation
                    for r in range(n_r):
                        ax = pos[q, rel[r, 0], 0]
                        ay = pos[q, rel[r, 0], 1]
                        ex = pos[q, rel[r, 1], 0] - ax
                        ey = pos[q, rel[r, 1], 1] - ay
                        l2 = ex * ex + ey * ey
                        if l2 <= 1e-12:
                            continue
                        rx = x - ax
                        ry = y - ay
                        sp = (rx * ex + ry * ey) / l2
                        if sp <= 0.0 or sp >= 1.0:
                            continue
                        cr = rx * ey - ry * ex
                        v = 4.0 * sp * (1.0 - sp) * np.exp(-(cr * cr / l2) * inv_rsig2)
                        if v > val:
                            val = v
                elif c == 1:  # social
                    if n_p > 0:
                        best = np.inf
                        for i in range(n_p):
                            dx = x - pos[q, i, 0]
                            dy = y - pos[q, i, 1]
                            ch = cos_h[q, i]
                            sh = sin_h[q, i]
                            u = dx * ch + dy * sh
                            w = -dx * sh + dy * ch
                            if u >= 0.0:
                                qq = 0.5 * (u * u * inv_f2[q, i] + w * w * inv_ss2)
                            else:
                                qq = 0.5 * (u * u * inv_sr2 + w * w * inv_ss2)
                            if qq < best:
                                best = qq
                        val = np.exp(-best)
                elif c == 2:  # goal deviation
                    dx = goal[0] - x
                    dy = goal[1] - y
                    if dx * dx + dy * dy > 1e-18:
                        diff = th - np.arctan2(dy, dx)
                        val = abs(np.arctan2(np.sin(diff), np.cos(diff)))
                elif c == 3:  # density
                    cnt = 0
                    for i in range(n_p):
                        dx = x - pos[q, i, 0]
                        dy = y - pos[q, i, 1]
                        if dx * dx + dy * dy <= drad2:
                            cnt += 1
                    val = float(cnt)
                elif c == 4:  # flow heading
                    ct = np.cos(th)
                    st = np.sin(th)
                    for g in range(n_fl):
                        if (
                            regions[g, 0] <= x <= regions[g, 2]
                            and regions[g, 1] <= y <= regions[g, 3]
                        ):
                            val += 1.0 - (ct * dirs[g, 0] + st * dirs[g, 1])
                elif c == 5:  # goal distance
                    val = np.hypot(goal[0] - x, goal[1] - y)
                elif c == 6:  # time
                    val = 1.0
                else:  # slipstream deficit
                    best = 0.0
                    for i in range(n_p):
                        if toward[q, i] <= 0.0:
                            continue
                        dx = x - pos[q, i, 0]
                        dy = y - pos[q, i, 1]
                        ch = cos_h[q, i]
                        sh = sin_h[q, i]
                        u = dx * ch + dy * sh
                        if u >= 0.0:
                            continue
                        same = np.cos(th - head[q, i])
                        if same <= 0.0:
                            continue
                        w = -dx * sh + dy * ch
                        ua = u + wd
                        qq = 0.5 * (ua * ua * inv_wl2 + w * w * inv_ww2)
                        v = toward[q, i] * same * np.exp(-qq)
                        if v > best:
                            best = v
                    val = 1.0 - best
                out[b, t, f] = val
    return out


@numba.njit(cache=True, nogil=True)
def trapezoid(rates, dt):  # pragma: no cover - compiled
    """``dt * (sum_t r_t - (r_0 + r_{T-1}) / 2)`` of ``rates`` (B, T, F) -> (B, F)."""
    n_b, n_t, n_f = rates.shape
    out = np.zeros((n_b, n_f))
    if n_t < 2:
        return out
    for b in range(n_b):
        for f in range(n_f):
            acc = 0.5 * (rates[b, 0, f] + rates[b, n_t - 1, f])
            for t in range(1, n_t - 1):
                acc += rates[b, t, f]
            out[b, f] = dt * acc
    return out
