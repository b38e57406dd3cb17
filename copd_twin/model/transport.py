"""Blood transport: tissue exchange, state-dependent delays and the brain (S.20-S.23, spec §8).

Systemic flow is integrated into a cumulative volume Q(t) = integral of q_sa [ml]. A ring buffer
records, every step, (t, Q, LV outflow contents, tissue outflow contents); a delayed signal is
read where Q equals Q(t) - V_del (S.23: the delay is the time the last V_del ml took to pass),
by binary search and linear interpolation.

Ring columns (RING_COLUMNS): t [s], Q [ml], c_O2, c_CO2 [ml/ml], z [mol/L] of the LV outflow,
then the same three of the tissue outflow.
"""

import math

import numpy as np

from .gas_laws import (co2_content, co2_pressure, hco3_equilibrium,
                       o2_content, o2_pressure_near)
from .jit import inline_kernel, kernel, window_kernel

RING_COLUMNS = ("t", "Q", "c_O2_lv", "c_CO2_lv", "z_lv", "c_O2_tis", "c_CO2_tis", "z_tis")
COL_LV = 2
COL_TISSUE = 5
# Columns of the per-window arterial look-ahead: contents after the arterial delay, the delay,
# and 1 where the look-up ran past the delay history (clamped to its oldest or newest sample).
AHEAD_COLUMNS = ("c_O2_Sa", "c_CO2_Sa", "z_Sa", "delay", "clamped")


def new_ring(n_rows: int) -> tuple[np.ndarray, np.ndarray]:
    """An empty ring (n_rows x 8) and its meta [head index, count]."""
    return np.zeros((n_rows, len(RING_COLUMNS))), np.zeros(2, dtype=np.int64)


@inline_kernel
def ring_push(ring, meta, t, Q, c_lv0, c_lv1, c_lv2, c_t0, c_t1, c_t2):
    """Append one row, overwriting the oldest when full."""
    n = ring.shape[0]
    head = meta[0] + 1
    if head == n:
        head = 0
    # element stores, not a row view: a view costs an atomic reference count in and out
    ring[head, 0], ring[head, 1] = t, Q
    ring[head, 2], ring[head, 3], ring[head, 4] = c_lv0, c_lv1, c_lv2
    ring[head, 5], ring[head, 6], ring[head, 7] = c_t0, c_t1, c_t2
    meta[0] = head
    meta[1] = min(meta[1] + 1, n)


WALK_MAX = 32   # rows a hinted look-up walks forward before it gives up for the binary search


@inline_kernel
def _row(first, i, n):
    """Physical row of logical index i (0 = oldest): wraps by one subtraction, no division."""
    r = first + i
    return r - n if r >= n else r


@inline_kernel
def ring_lookup_from(ring, meta, Q_target, col, out, hint):
    """Values where Q = Q_target: out[0:3] = columns col..col+2, out[3] = time [s]; returns
    (flag, row).

    flag is 0 when Q_target lies inside the history, -1 (oldest row used) when it is older than
    the history, +1 (newest row used) when it is newer than the last row.

    ``hint``: the physical row where the caller's previous look-up found its bracket (-1:
    none); ``row`` is this look-up's, for the next (``hint`` back when outside the history).
    A caller whose targets increase (one per step) finds the next bracket a few rows on, so the
    search walks forward from there and falls back to the binary search otherwise. While Q
    does not decrease (q_sa >= 0: arterial pressure above venous) both find the same bracket,
    the last row with Q <= Q_target, so the result does not depend on the hint; either way it
    is deterministic.
    """
    n = ring.shape[0]
    count = meta[1]
    first = meta[0] - count + 1      # physical row of the oldest sample, in [0, n)
    if first < 0:
        first += n
    lo_q = ring[first, 1]
    hi_q = ring[meta[0], 1]
    if Q_target <= lo_q or Q_target >= hi_q:
        r = first if Q_target <= lo_q else meta[0]
        for k in range(3):
            out[k] = ring[r, col + k]
        out[3] = ring[r, 0]
        return (-1 if Q_target <= lo_q else 1), hint
    lo, hi = 0, count - 1            # invariant: Q[lo] <= Q_target < Q[hi]
    if hint >= 0:
        h = hint - first
        if h < 0:
            h += n
        if h < count - 1 and ring[hint, 1] <= Q_target:
            walked = 0
            while walked < WALK_MAX and ring[_row(first, h + 1, n), 1] <= Q_target:
                h += 1
                walked += 1
            if walked < WALK_MAX:    # Q[h] <= Q_target < Q[h + 1]
                lo, hi = h, h + 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if ring[_row(first, mid, n), 1] <= Q_target:
            lo = mid
        else:
            hi = mid
    # rows by index: a row view would cost an atomic reference count in and out
    a = _row(first, lo, n)
    b = _row(first, hi, n)
    Q_a, Q_b = ring[a, 1], ring[b, 1]
    w = (Q_target - Q_a) / (Q_b - Q_a) if Q_b > Q_a else 0.0
    for k in range(3):
        out[k] = ring[a, col + k] + w * (ring[b, col + k] - ring[a, col + k])
    out[3] = ring[a, 0] + w * (ring[b, 0] - ring[a, 0])
    return 0, a


@inline_kernel
def ring_lookup(ring, meta, Q_target, col, out):
    """:func:`ring_lookup_from` with no hint; returns the flag only."""
    return ring_lookup_from(ring, meta, Q_target, col, out, -1)[0]


@kernel
def tissue_outflow(c_O2_Sa, c_CO2_Sa, q_tis, met, tp, bp):
    """Systemic tissue outflow contents (S.20-S.21) at tissue flow q_tis [ml/s], metabolism
    scale met.

    q_tis is the systemic flow smoothed over the beats (:func:`tissue_flow_step`): divided by
    the pulsatile q_sa, M would make the outflow swing within each beat, and the venous delay
    (which carries contents per volume) would then return a few per cent more or less gas than
    the tissues exchanged. Tissue carbonic anhydrase re-equilibrates bicarbonate with the
    venous p_CO2 [CHOICE].
    """
    q = max(q_tis, tp.q_min)
    c_CO2 = c_CO2_Sa + tp.M_S_CO2 * met / q
    c_O2 = max(c_O2_Sa - tp.M_S_O2 * met / q, 0.0)
    return c_O2, c_CO2, hco3_equilibrium(co2_pressure(c_CO2, c_O2, bp), bp)


@kernel
def tissue_flow_step(q_tis, q_sa, decay):
    """q_tis [ml/s] after a step h of dq_tis/dt = (q_sa - q_tis) / tau_tissue with q_sa held;
    ``decay`` = exp(-h / tau_tissue), the caller's once per window."""
    return q_sa + (q_tis - q_sa) * decay


@window_kernel
def arterial_lookahead(ring, meta, t_start, Q_start, q_bar, dt, n, V_del_a, ahead, work):
    """Fill ``ahead`` (n x 5, AHEAD_COLUMNS) with the arterial contents, the delay and the
    clamp flag of the window at t_start.

    The flow inside that window is not known yet; the cumulative volume is extrapolated with the
    mean flow q_bar of the window before [CHOICE]. With the delay (~16 s) far longer than a window
    (~1 s) this shifts the lookup point by a fraction of a beat. Returns the number of samples
    that fell outside the history (clamped; 0 in a healthy run).
    """
    clamped = 0
    hint = -1
    for j in range(n):
        s = (j + 0.5) * dt
        flag, hint = ring_lookup_from(ring, meta, Q_start + q_bar * s - V_del_a, COL_LV, work,
                                      hint)
        if flag != 0:
            clamped += 1
        ahead[j, 0], ahead[j, 1], ahead[j, 2] = work[0], work[1], work[2]
        ahead[j, 3] = t_start + s - work[3]
        ahead[j, 4] = 1.0 if flag != 0 else 0.0
    return clamped


@kernel
def brain_step(c_B, c_Sa, M, q_B, V, h):
    """Exact update over h [s] of V dc/dt = M + q_B (c_Sa - c) (spec §8), all held."""
    c_eq = c_Sa + M / q_B
    return c_eq + (c_B - c_eq) * math.exp(-q_B * h / V)


@kernel
def brain_flow(q_tis, fp, tp):
    """Cerebral flow q_B [ml/s]: the brain's share CBF_f of the delivered, beat-smoothed
    systemic flow q_tis [ml/s] (floored at q_min), not the CBF law's demand (docs/model.md)."""
    return fp.CBF_f * max(q_tis, tp.q_min)


@window_kernel
def brain_window(x_brain, ahead, q_B, dt, n, tp, bp, gases, every):
    """Advance the brain over one window fed by ``ahead`` at cerebral flow q_B [ml/s]; fill the
    sensor signals ``gases``.

    gases rows: p_O2_Sa, p_CO2_Sa, z_Sa, p_O2_B, p_CO2_B, z_B [mmHg, mol/L], arterial delay [s].
    The arterial rows are every step's. The brain (time constant V_B / q_B ~ 80 s) is
    advanced in blocks of ``every`` steps, exactly for the block's mean arterial contents, and
    its pressures, known at the block ends, are interpolated linearly to
    each step's midpoint (multi-rate, issue 16: one inversion of the O2 curve per block
    instead of one per step; the brain values move by ~1e-4 of themselves in 10 ms).
    ``x_brain`` = [c_O2_B, c_CO2_B], updated in place.
    """
    # each inversion of the O2 curve starts from the previous sample (gases holds the last
    # window's on entry, row 0 arterial, row 3 brain)
    guess_a = gases[0, n - 1]
    p_O2_B0 = o2_pressure_near(max(x_brain[0], 0.0), gases[3, n - 1], bp)
    p_CO2_B0 = co2_pressure(x_brain[1], x_brain[0], bp)
    j0 = 0
    while j0 < n:
        m = min(every, n - j0)
        s_O2 = s_CO2 = 0.0
        for j in range(j0, j0 + m):
            c_O2_Sa, c_CO2_Sa = ahead[j, 0], ahead[j, 1]
            p_O2_Sa = o2_pressure_near(c_O2_Sa, guess_a, bp)
            guess_a = p_O2_Sa
            p_CO2_Sa = co2_pressure(c_CO2_Sa, c_O2_Sa, bp)
            gases[0, j] = p_O2_Sa
            gases[1, j] = p_CO2_Sa
            gases[2, j] = ahead[j, 2]
            gases[6, j] = ahead[j, 3]
            s_O2 += c_O2_Sa
            s_CO2 += c_CO2_Sa
        h = m * dt
        x_brain[0] = brain_step(x_brain[0], s_O2 / m, -tp.M_B_O2, q_B, tp.V_B_O2, h)
        x_brain[1] = brain_step(x_brain[1], s_CO2 / m, tp.M_B_CO2, q_B, tp.V_B_CO2, h)
        p_O2_B1 = o2_pressure_near(max(x_brain[0], 0.0), p_O2_B0, bp)
        p_CO2_B1 = co2_pressure(x_brain[1], x_brain[0], bp)
        for j in range(j0, j0 + m):
            w = (j - j0 + 0.5) / m
            gases[3, j] = p_O2_B0 + w * (p_O2_B1 - p_O2_B0)
            gases[4, j] = p_CO2 = p_CO2_B0 + w * (p_CO2_B1 - p_CO2_B0)
            gases[5, j] = hco3_equilibrium(p_CO2, bp)
        p_O2_B0, p_CO2_B0 = p_O2_B1, p_CO2_B1
        j0 += m


def initial_contents(ini, bp):
    """Initial blood contents (MODEL_SPEC §11): LV/arterial from the initial arterial gases."""
    c_O2 = o2_content(ini.p_O2_Sa, bp)
    c_CO2 = co2_content(ini.p_CO2_Sa, c_O2, bp)
    return c_O2, c_CO2, hco3_equilibrium(ini.p_CO2_Sa, bp)
