"""The candidate search of :func:`bench.analysis.path.project_on_path`, compiled (numba): the same numbers.

:func:`project_on_path` finds, per sample, the closest segment of the path in
two passes (a coarse one over every ``m``-th point, then the fine segments
about the coarse answer), each over a window of candidates with masks (the
time window, the tangent's turn). In numpy that is some 40 passes over a
(samples x candidates) array per pass, 8-20 ms per 30 s run at 100 Hz, the
largest part of ``bench run``'s metrics. :func:`search` is the same search one
sample at a time, every candidate's arithmetic written as numpy evaluates it
(the same IEEE operations in the same order, ``np.clip``'s
``min(max(v, lo), hi)``, ``np.argmin``'s first minimum and first NaN), so it
returns the same segment, parameter and squared distance bit for bit (a test
compares the two on every shipped case and disturbance). The trigonometry and
the square root stay in numpy, in :func:`project_on_path`.

Imported by :func:`project_on_path` only where numba is already loaded (the
simulation loaded it: ``bench run``, sweeps, the leaderboard); elsewhere the
numpy passes run, and numba is not imported for this alone (its start-up is
0.3-0.5 s). ``AUV_BENCH_PATH_SEARCH=numpy`` forces the numpy passes.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba.extending import register_jitable

__all__ = ["search"]


@register_jitable
def _clip(v, lo, hi):
    """``np.clip`` of a float: ``min(max(v, lo), hi)``, a NaN kept (numpy's ``_NPY_CLIP``)."""
    if not (math.isnan(v) or v > lo):
        v = lo
    if not (math.isnan(v) or v < hi):
        v = hi
    return v


@register_jitable
def _distance(px, py, ax, ay, sx, sy, inv, lo, hi):
    """One candidate of :meth:`bench.analysis.path._Segments.distance`: squared distance and ``u``."""
    dx, dy = px - ax, py - ay
    u = _clip((dx * sx + dy * sy) * inv, lo, hi)
    dx -= u * sx
    dy -= u * sy
    return dx * dx + dy * dy, u


@register_jitable
def _better(v, best) -> bool:
    """``np.argmin``'s order: the first NaN, else the first strictly smaller value."""
    if math.isnan(best):
        return False
    return math.isnan(v) or v < best


@numba.njit(cache=True, nogil=True)
def search(tk, xk, yk, thk, ic, tp, theta, g, tg, thg, coarse, fine, window, max_turn, cw, h):
    """Per sample ``i`` (time ``tk``, position ``xk, yk``, the reference's tangent angle ``thk``, its coarse segment
    ``ic``): the fine segment ``j``, the parameter ``u`` and the squared distance of the closest point, as the
    numpy passes of :func:`bench.analysis.path.project_on_path` choose them. ``coarse``, ``fine``: the rows
    ``x, y, sx, sy, inv, lo, hi`` of the two polylines' segments (:class:`bench.analysis.path._Segments`)."""
    n = len(tk)
    G2 = len(g) - 2  # the last coarse segment
    P2 = len(tp) - 2  # the last fine segment
    nc = 2 * cw + 1
    out_j = np.empty(n, np.int64)
    out_u = np.empty(n)
    out_d2 = np.empty(n)
    turn = np.empty(nc, np.bool_)
    for i in range(n):
        t, px, py, th = tk[i], xk[i], yk[i], thk[i]
        lo_t, hi_t = t - window, t + window
        # coarse pass: the candidates ic - cw .. ic + cw, contiguous from ic within the turn bound
        for c in range(nc):
            I = ic[i] + c - cw
            inside = I >= 0 and I <= G2
            Ic = min(max(I, 0), G2)
            turn[c] = inside and abs(thg[Ic] - th) <= max_turn and abs(thg[Ic + 1] - th) <= max_turn
        turn[cw] = True
        for c in range(cw + 1, nc):  # forward: and-accumulated from cw
            turn[c] = turn[c] and turn[c - 1]
        for c in range(cw - 1, -1, -1):  # backward
            turn[c] = turn[c] and turn[c + 1]
        best_v, best_c, best_u = 0.0, 0, 0.0
        for c in range(nc):
            I = ic[i] + c - cw
            Ic = min(max(I, 0), G2)
            ok = turn[c] and I >= 0 and I <= G2 and tg[Ic + 1] >= lo_t and tg[Ic] <= hi_t
            d2, u = _distance(px, py, coarse[0, Ic], coarse[1, Ic], coarse[2, Ic], coarse[3, Ic], coarse[4, Ic],
                              coarse[5, Ic], coarse[6, Ic])
            v = d2 if (ok or c == cw) else np.inf
            if c == 0 or _better(v, best_v):
                best_v, best_c, best_u = v, c, u
        best = min(max(ic[i] + best_c - cw, 0), G2)
        # fine pass: the segments about the closest point of the best coarse segment
        step = int(math.floor(_clip(best_u, 0.0, 1.0) * (g[best + 1] - g[best])))
        centre = min(max(g[best] + step, 0), P2)
        best_v, best_j, best_u, best_d2 = 0.0, 0, 0.0, 0.0
        for c in range(2 * h + 1):
            J = centre + c - h
            Jc = min(max(J, 0), P2)
            ok = J >= 0 and J <= P2 and tp[Jc + 1] >= lo_t and tp[Jc] <= hi_t and (
                abs(theta[Jc] - th) <= max_turn or abs(theta[Jc + 1] - th) <= max_turn)
            d2, u = _distance(px, py, fine[0, Jc], fine[1, Jc], fine[2, Jc], fine[3, Jc], fine[4, Jc], fine[5, Jc],
                              fine[6, Jc])
            v = d2 if (ok or c == h) else np.inf
            if c == 0 or _better(v, best_v):
                best_v, best_j, best_u, best_d2 = v, Jc, u, d2
        out_j[i], out_u[i], out_d2[i] = best_j, best_u, best_d2
    return out_j, out_u, out_d2
