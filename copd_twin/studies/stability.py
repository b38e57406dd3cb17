"""Study ``stability``: loop gain and margins of the chemoreflex and heart-rate loops (issue 13).

The closed loop (process -> sensor -> controller -> actuator -> process, :mod:`..model.loop`)
is broken at the controller's input, the ``sensed_gases`` signal. Around an operating point
(the mean sensed gases of a settled closed-loop run) the controller is fed the operating
point's constant values plus a small multisine on ONE of its three used inputs, and the
sensor's outputs are recorded:

- ``co2``: ``p_co2_s`` [mmHg], the averaged (arterial + brain) CO2 of S.25, the CO2 term of
  the ventilatory demand;
- ``o2``: ``p_o2_sa_s`` [mmHg], the peripheral (arterial) O2, the hypoxic term of the demand
  and the O2 term of the heart-rate law (S.39);
- ``hr_co2``: ``p_co2_sa_s`` [mmHg], the peripheral (arterial) CO2, read only by the
  heart-rate law.

(``p_o2_s`` and ``hco3_s`` reach the controller but are not read by it.) The frequency response
P_ij(jw) = dY_i/dU_j [mmHg/mmHg] of each channel pair is the ratio of the Fourier coefficients
of output and input at the multisine's lines (integer numbers of periods over the record, so the
breathing limit cycle at ~0.2 Hz and the heart beat fall between the lines). The return ratio
is L = -P (negative feedback: more CO2 -> more ventilation -> less CO2). Each element is fitted
by a delay and two lags, K exp(-sT) / ((1 + s tau1)(1 + s tau2)), and the margins are read on
the fitted curves:

- SISO margins of the CO2 loop, the O2 loop and the heart-rate CO2 loop, each with the other
  channels held (open) at the operating point;
- the MIMO margins of the whole 3 x 3 loop by the generalized Nyquist criterion: the
  eigenloci of L(jw) (the plant is open-loop stable, so the closed loop is stable iff no
  eigenlocus encircles -1); gain margin = the least factor k > 0 with det(I + k L(jw)) = 0.

Validation: the same parameters in the ordinary closed loop (:class:`..model.loop.ClosedLoop`)
from its start-up transient; the breath-averaged minute ventilation V_E [L/min] either settles
(stable) or keeps a slow oscillation of period near 1/f_180 (periodic breathing, unstable).
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
from scipy import optimize, signal

from ..measures.tpss import minute_ventilation
from ..model.loop import ClosedLoop
from ..model.params import Params
from ..model.scenario import Scenario
from .cases import CachedTask, Protocol

NAME = "stability"
TITLE = "Stability of the chemoreflex and heart-rate loops (loop gain, margins)"

# controller inputs that the controller reads: (channel, sensed_gases field, description)
CHANNELS = (("co2", "p_co2_s", "sensed (arterial + brain) pCO2 -> ventilatory demand"),
            ("o2", "p_o2_sa_s", "arterial pO2 -> hypoxic demand and heart rate"),
            ("hr_co2", "p_co2_sa_s", "arterial pCO2 -> heart rate"))
FIELDS = tuple(c[1] for c in CHANNELS)
# multisine amplitude per line [mmHg]; small against the maps' curvature (span 9 mmHg, the O2
# ceiling ~4 mmHg above the resting PaO2)
AMPLITUDE = {"co2": 0.12, "o2": 0.25, "hr_co2": 0.2}

# the variants of the analysis: (name, chemoreflex changes, what it tests)
_C = Params().chemoreflex
VARIANTS = (
    ("default", {}, f"current parameters (tau_g {_C.tau_g:g} s, co2_span {_C.co2_span:g} mmHg, "
                    f"o2_gain {_C.o2_gain:g} {'additive' if _C.o2_additive > 0.5 else 'multiplied'})"),
    ("no smoothing", {"tau_g": 0.05}, f"tau_g {_C.tau_g:g} -> 0.05 s"),
    ("co2_span x2", {"co2_span": 2.0 * _C.co2_span},
     f"co2_span {_C.co2_span:g} -> {2.0 * _C.co2_span:g} mmHg (half the CO2 loop gain)"),
    ("o2 multiplicative", {"o2_additive": 0.0, "o2_gain": 1.0},
     "hypoxic term multiplies the CO2 term, full weight (spec §7 form)"),
    (f"o2_gain {2.0 * _C.o2_gain:g}", {"o2_gain": 2.0 * _C.o2_gain}, "hypoxic weight doubled"),
)


# --- settings -------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Settings:
    """Durations [s] and lines of one identification."""
    warmup: float = 1200.0      # closed-loop run to the operating point ...
    average: float = 400.0      # ... whose final seconds give it (and the V_E oscillation)
    settle: float = 300.0       # broken loop at the operating point before the record
    record: float = 1800.0      # multisine record (base period); lines k / record [Hz]
    harmonics: tuple = (1, 2, 3, 4, 6, 8, 10, 12, 15, 18, 21, 24, 27, 30, 33, 36, 40, 44, 48,
                        54, 60, 68, 76, 86, 96, 108)

    @classmethod
    def quick(cls) -> "Settings":
        """A smoke test (CI): shorter runs and fewer lines; margins indicative only."""
        return cls(warmup=400.0, average=150.0, settle=100.0, record=600.0,
                   harmonics=(1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 16, 18, 20, 22,
                              25, 28, 32, 36))

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v
                for k, v in dataclasses.asdict(self).items()}


# --- the broken loop ------------------------------------------------------------------------
def scenario_at(fio2: float) -> Scenario:
    return Scenario(name=f"stability-fio2-{fio2:g}", duration=1.0, fio2=((0.0, fio2),))


def settled_loop(params: Params, fio2: float, settings: Settings) -> tuple[ClosedLoop, dict]:
    """Closed loop run ``settings.warmup`` s at inspired O2 ``fio2``; returns the loop (state
    at the end) and the operating point: mean sensed gases [mmHg] over the final
    ``settings.average`` s, mean V_E [L/min] and heart rate [1/min]."""
    loop = ClosedLoop(params, scenario_at(fio2))
    loop.run(settings.warmup - settings.average, record=False)
    tr = loop.run(settings.average)
    op = {f: float(np.mean(tr["signals." + f])) for f in FIELDS}
    op["ve_l_min"] = minute_ventilation(tr)
    op["heart_rate_bpm"] = float(np.mean(tr["actuator.heart_rate"]))
    op["arterial_delay_s"] = float(np.mean(tr["signals.arterial_delay"]))
    op.update(ve_oscillation(tr["process.airflow"], tr.dt))
    return loop, op


def ve_oscillation(airflow: np.ndarray, dt: float) -> dict:
    """Slow oscillation of the minute ventilation in a closed-loop record.

    V_E(t) = 60 max(airflow, 0) [L/min], low-passed (2nd-order Butterworth, 0.06 Hz, zero
    phase) to remove the breaths; returns its relative amplitude ``ve_osc`` = std / mean [1]
    over the record, the same over the first and the second half (``ve_osc_first``,
    ``ve_osc_second``: growing, sustained or decaying) and the period [s] of its largest
    spectral line between 10 and 200 s."""
    n = int(round(1.0 / dt))
    q = 60.0 * np.clip(airflow[: (airflow.size // n) * n], 0.0, None).reshape(-1, n).mean(1)
    b, a = signal.butter(2, 0.06, fs=1.0)
    ve = signal.filtfilt(b, a, q)[20:-20]
    half = ve.size // 2
    f, pxx = signal.periodogram(ve - ve.mean(), fs=1.0)
    sel = (f > 1 / 200.0) & (f < 0.1)
    return {"ve_osc": float(ve.std() / ve.mean()),
            "ve_osc_first": float(ve[:half].std() / ve[:half].mean()),
            "ve_osc_second": float(ve[half:].std() / ve[half:].mean()),
            "ve_osc_period_s": float(1.0 / f[sel][np.argmax(pxx[sel])]) if sel.any() else None}


RIPPLE_HP = (4, 0.1)     # order, corner [Hz] of the high-pass that lets the breath ripple through


def run_broken(loop: ClosedLoop, inputs, n_windows: int, ripple: bool = True) -> dict:
    """Advance a copy of ``loop`` ``n_windows`` windows with the loop broken at the controller's
    input: ``inputs(t, sensed)`` -> dict of the controller inputs to use over the window (step
    start times ``t`` [s], the sensor's outputs ``sensed``). Returns per-window means of the
    sensor outputs (FIELDS) and of what was fed, V_E [L/min] and the heart rate [1/min]."""
    loop = copy.deepcopy(loop)
    n, dt = loop.n, loop.params.numerics.dt
    out = {f: np.empty(n_windows) for f in FIELDS}
    fed = {f: np.empty(n_windows) for f in FIELDS}
    ve, hr = np.empty(n_windows), np.empty(n_windows)
    sos = signal.butter(RIPPLE_HP[0], RIPPLE_HP[1], "highpass", fs=1.0 / dt, output="sos")
    zi = {f: np.zeros((sos.shape[0], 2)) for f in FIELDS}
    sensed = {}

    def feed(k, value):
        sensed.update(value)
        u = dict(value)
        u.update(inputs((k * n + np.arange(n)) * dt, value))
        if ripple:   # the within-breath ripple of the sensed signals passes the break
            for f in FIELDS:
                hp, zi[f] = signal.sosfilt(sos, value[f], zi=zi[f])
                u[f] = u[f] + hp
        return u

    for w in range(n_windows):
        res = loop.step({"sensed_gases": feed})
        for f in FIELDS:
            out[f][w] = sensed[f].mean()
            fed[f][w] = np.mean(res["signals"]["sensed_gases"][f])
        ve[w] = 60.0 * np.clip(loop.monitor(res["monitors"], "process.airflow"), 0.0, None).mean()
        hr[w] = loop.monitor(res["monitors"], "actuator.heart_rate").mean()
    return {"y": out, "u": fed, "ve": ve, "hr": hr, "window": n * dt}


def multisine(t: np.ndarray, period: float, harmonics, amplitude: float) -> np.ndarray:
    """Sum of cosines at k / period [Hz] with Schroeder phases (low crest factor) [mmHg]."""
    K = len(harmonics)
    out = np.zeros_like(t)
    for j, k in enumerate(harmonics):
        out += amplitude * np.cos(2.0 * np.pi * k * t / period - np.pi * j * (j + 1) / K)
    return out


def frequency_response(loop: ClosedLoop, op: dict, channel: str, settings: Settings) -> dict:
    """P_i,channel(jw) [1] for every output i at the multisine lines; also the broken loop's
    mean outputs (its equilibrium with the inputs at ``op``)."""
    field = dict((c[0], c[1]) for c in CHANNELS)[channel]
    amp = AMPLITUDE[channel]
    n_settle = int(round(settings.settle / loop.params.numerics.window))
    n_rec = int(round(settings.record / loop.params.numerics.window))

    def inputs(t, sensed):
        u = {f: np.full(t.size, op[f]) for f in FIELDS}
        if t[0] >= t_start - 1e-9:
            u[field] = op[field] + multisine(t - t_start, settings.record, settings.harmonics,
                                             amp)
        return u

    t_start = loop.t + settings.settle
    res = run_broken(loop, inputs, n_settle + n_rec)
    h = np.asarray(settings.harmonics)
    win = res["window"]
    U = harmonic_fit(res["u"][field][n_settle:], h)
    P, noise = {}, {}
    for f in FIELDS:
        Y = harmonic_fit(res["y"][f][n_settle:], h)
        P[f] = Y / U
        # noise floor: the same regression at the unexcited lines between the excited ones
        other = np.setdiff1d(np.arange(1, h.max() + 1), h)
        noise[f] = float(np.median(np.abs(harmonic_fit(res["y"][f][n_settle:], other))))
    mean_out = {f: float(res["y"][f][n_settle:].mean()) for f in FIELDS}
    return {"f_hz": (h / (n_rec * win)).tolist(), "P": {f: P[f] for f in FIELDS},
            "U": np.abs(U).tolist(), "noise": noise,
            "mean_out": mean_out, "ve_mean": float(res["ve"][n_settle:].mean())}


def harmonic_fit(y: np.ndarray, harmonics) -> np.ndarray:
    """Complex amplitudes of y (one sample per window) at k / len(y) cycles per sample for k in
    ``harmonics``: least squares jointly with a quadratic trend (the slow drift left after the
    loop is broken), so that Y_k = amplitude exp(i phase) of a cos(2 pi k j / N + phase)."""
    n = y.size
    j = np.arange(n) / n
    cols = [np.ones(n), j - 0.5, (j - 0.5) ** 2]
    for k in harmonics:
        cols += [np.cos(2 * np.pi * k * j), np.sin(2 * np.pi * k * j)]
    A = np.column_stack(cols)
    c = np.linalg.lstsq(A, y, rcond=None)[0][3:]
    return c[0::2] - 1j * c[1::2]


def static_gain(loop: ClosedLoop, op: dict, channel: str, delta: float, settle: float = 500.0,
                average: float = 200.0) -> dict:
    """Finite-difference DC gain dY_i/dU_channel [1]: two broken-loop runs with the channel held
    at op -/+ delta [mmHg], means of their final ``average`` s."""
    field = dict((c[0], c[1]) for c in CHANNELS)[channel]
    n = int(round((settle + average) / loop.params.numerics.window))
    n_avg = int(round(average / loop.params.numerics.window))
    means = []
    for sign in (-1.0, 1.0):
        def inputs(t, sensed, sign=sign):
            u = {f: np.full(t.size, op[f]) for f in FIELDS}
            u[field] = u[field] + sign * delta
            return u
        res = run_broken(loop, inputs, n)
        means.append({f: float(res["y"][f][-n_avg:].mean()) for f in FIELDS})
    return {f: (means[1][f] - means[0][f]) / (2.0 * delta) for f in FIELDS}


# --- fits and margins -----------------------------------------------------------------------
def lag_delay(s: np.ndarray, K: float, T: float, tau1: float, tau2: float) -> np.ndarray:
    """K exp(-sT) / ((1 + s tau1)(1 + s tau2)) at complex frequencies s [1/s]."""
    return K * np.exp(-s * T) / ((1.0 + s * tau1) * (1.0 + s * tau2))


def fit_element(f_hz, P, f_max: float = 0.012) -> dict:
    """Least-squares fit (on the lines up to ``f_max`` [Hz], below the recirculation resonance
    near 1 / (arterial + venous delay)) of :func:`lag_delay` to P(j 2 pi f) (residuals
    relative to the largest |P| / 10 or |P|, whichever is larger); returns K [1], T, tau1, tau2 [s] and the rms relative
    error."""
    f_hz, P = np.asarray(f_hz), np.asarray(P)
    keep = f_hz <= f_max
    f_hz, P = f_hz[keep], P[keep]
    s = 2j * np.pi * f_hz
    scale = np.maximum(np.abs(P), 0.1 * np.abs(P).max() + 1e-12)

    def resid(x):
        r = (lag_delay(s, *x) - P) / scale
        return np.concatenate([r.real, r.imag])
    K0 = float(np.sign(P[0].real) * np.abs(P[0]))
    best = None
    for T0 in (2.0, 8.0, 16.0, 25.0):
        for tau0 in (5.0, 30.0, 100.0):
            try:
                r = optimize.least_squares(resid, [K0, T0, tau0, 0.2 * tau0],
                                           bounds=([-np.inf, 0, 0, 0], [np.inf, 120, 2000, 2000]))
            except ValueError:
                continue
            if best is None or r.cost < best.cost:
                best = r
    K, T, tau1, tau2 = best.x
    tau1, tau2 = max(tau1, tau2), min(tau1, tau2)
    rms = float(np.sqrt(np.mean(np.abs((lag_delay(s, K, T, tau1, tau2) - P) / scale) ** 2)))
    return {"K": float(K), "T": float(T), "tau1": float(tau1), "tau2": float(tau2), "rms": rms}


def dense_grid(f_max: float = 0.5, n: int = 6000) -> np.ndarray:
    return np.logspace(-5, np.log10(f_max), n)


def margins(f: np.ndarray, L: np.ndarray, f_min: float = 0.0) -> dict:
    """Margins of one (SISO or eigen-) locus L(j 2 pi f), f increasing from ~0.

    dc: L at the lowest f; f_c [Hz]: first crossing of |L| = 1 downwards; pm [deg]: 180 +
    phase at f_c (phase unwrapped from its value at f -> 0); f_180 [Hz]: first crossing of
    the phase through -180 deg; gm [1]: 1 / |L(f_180)| (> 1 stable). ``stable``: gm > 1.
    Crossings below ``f_min`` [Hz] are not read (the identified band starts there; below it
    the curve is the fit's extrapolation).
    """
    mag = np.abs(L)
    ph = np.degrees(np.unwrap(np.angle(L)))
    ph -= 360.0 * np.round(ph[0] / 360.0)
    out = {"dc": float(L[0].real), "f_c": None, "pm": float("inf"), "f_180": None,
           "gm": float("inf")}
    band = f[1:] >= f_min
    i = np.flatnonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0) & band)
    if i.size:
        i = i[0]
        w = (mag[i] - 1.0) / (mag[i] - mag[i + 1])
        out["f_c"] = float(f[i] + w * (f[i + 1] - f[i]))
        out["pm"] = float(180.0 + ph[i] + w * (ph[i + 1] - ph[i]))
    i = np.flatnonzero((ph[:-1] > -180.0) & (ph[1:] <= -180.0) & band)
    if i.size:
        i = i[0]
        w = (ph[i] + 180.0) / (ph[i] - ph[i + 1])
        out["f_180"] = float(f[i] + w * (f[i + 1] - f[i]))
        out["gm"] = float(1.0 / (mag[i] + w * (mag[i + 1] - mag[i])))
    out["stable"] = bool(out["gm"] > 1.0)
    return out


def eigenloci(L: np.ndarray) -> np.ndarray:
    """Eigenvalues of L(jw) (len(f), 3), each column tracked by continuity along f."""
    import itertools
    lam = np.linalg.eigvals(L)
    perms = list(itertools.permutations(range(L.shape[1])))
    for k in range(1, lam.shape[0]):
        prev = lam[k - 1]
        best = min(perms, key=lambda p: np.sum(np.abs(lam[k, list(p)] - prev)))
        lam[k] = lam[k, list(best)]
    return lam


def mimo_margins(f: np.ndarray, L: np.ndarray, f_min: float = 0.0) -> dict:
    """Generalized Nyquist: each eigenlocus' margins (crossings from ``f_min`` [Hz] up); the
    loop's are the worst of them. ``extrapolated_gm``: the worst gain margin a crossing below
    f_min would give (reported, not read: there the loci are the fits' extrapolation, whose
    DC cross-couplings come out complex, and the eigenloci of a conjugate pair start off the
    real axis)."""
    lam = eigenloci(L)
    loci = [margins(f, lam[:, i], f_min) for i in range(lam.shape[1])]
    below = min(margins(f, lam[:, i])["gm"] for i in range(lam.shape[1]))
    gm = min(m["gm"] for m in loci)
    pm = min(m["pm"] for m in loci)
    worst = min(range(len(loci)), key=lambda i: loci[i]["gm"])
    # encirclements of the origin by det(I + L) over -inf..inf (= twice the 0..inf winding)
    d = np.linalg.det(np.eye(L.shape[1]) + L)
    wind = float((np.unwrap(np.angle(d))[-1] - np.angle(d[0])) / np.pi)
    return {"gm": gm, "pm": pm, "f_180": loci[worst]["f_180"], "f_c": loci[worst]["f_c"],
            "dc": loci[worst]["dc"], "stable": bool(gm > 1.0), "loci": loci,
            "det_winding": wind, "extrapolated_gm": below}


def response_curve(f_lines, P_lines, fit: dict, f: np.ndarray) -> np.ndarray:
    """P on the grid ``f`` [Hz]: the measured lines, interpolated linearly in log f (log |P| and
    the unwrapped phase); below the first line the fitted model, scaled to meet it there; above
    the last line the fitted model's decay, scaled the same way at the last line."""
    f_lines, P_lines = np.asarray(f_lines), np.asarray(P_lines)
    s = 2j * np.pi * f
    args = [fit[k] for k in ("K", "T", "tau1", "tau2")]
    model = lag_delay(s, *args)
    m_lines = lag_delay(2j * np.pi * f_lines, *args)
    # phase of the data unwrapped starting from the model's (continuous from f -> 0)
    ph_model0 = np.unwrap(np.angle(lag_delay(2j * np.pi * np.concatenate(([1e-6], f_lines[:1])),
                                             *args)))[-1]
    ph = np.unwrap(np.concatenate(([ph_model0], np.angle(P_lines))))[1:]
    lf, llines = np.log(f), np.log(f_lines)
    out = np.exp(np.interp(lf, llines, np.log(np.abs(P_lines)))
                 + 1j * np.interp(lf, llines, ph))
    lo, hi = f < f_lines[0], f > f_lines[-1]
    out[lo] = model[lo] * (P_lines[0] / m_lines[0])
    out[hi] = model[hi] * (P_lines[-1] / m_lines[-1])
    return out


# --- one operating point, analysed ----------------------------------------------------------
def analyse(params: Params, fio2: float, settings: Settings = Settings(),
            f_grid: np.ndarray | None = None) -> dict:
    """Identify the 3 x 3 loop at the operating point of ``params`` at inspired O2 ``fio2``
    and read its margins; JSON-able (complex values as [re, im] lists)."""
    loop, op = settled_loop(params, fio2, settings)
    f = dense_grid() if f_grid is None else f_grid
    lines, fits, noise, means = {}, {}, {}, {}
    L = np.empty((f.size, 3, 3), dtype=complex)
    for j, (ch, _, _) in enumerate(CHANNELS):
        fr = frequency_response(loop, op, ch, settings)
        lines[ch] = {fi: fr["P"][fi] for fi in FIELDS}
        fits[ch] = {fi: fit_element(fr["f_hz"], fr["P"][fi]) for fi in FIELDS}
        noise[ch] = {fi: fr["noise"][fi] / (fr["U"][0] + 1e-12) for fi in FIELDS}
        means[ch] = fr["mean_out"]
        for i, fi in enumerate(FIELDS):
            L[:, i, j] = -response_curve(fr["f_hz"], fr["P"][fi], fits[ch][fi], f)
    f_lines = fr["f_hz"]
    siso = {ch: margins(f, L[:, i, i], f_lines[0]) for i, (ch, _, _) in enumerate(CHANNELS)}
    for i, (ch, field, _) in enumerate(CHANNELS):
        siso[ch]["dc_fit"] = -fits[ch][field]["K"]
        siso[ch]["delay_fit_s"] = fits[ch][field]["T"]
    mimo = mimo_margins(f, L, f_lines[0])
    # the curves kept for the figures: the measured lines and the eigenloci on a coarse grid
    keep = np.unique(np.geomspace(1, f.size, 400).astype(int) - 1)
    lam = eigenloci(L)[keep]
    return {
        "fio2": fio2, "op": op, "f_lines_hz": list(f_lines),
        "lines": {ch: {fi: [[float(z.real), float(z.imag)] for z in -np.asarray(v)]
                       for fi, v in d.items()} for ch, d in lines.items()},
        "fits": fits, "noise_rel": noise, "broken_means": means, "siso": siso,
        "mimo": {k: v for k, v in mimo.items()},
        "curves": {"f_hz": f[keep].tolist(),
                   "L_diag": {ch: [[float(z.real), float(z.imag)] for z in L[keep, i, i]]
                              for i, (ch, _, _) in enumerate(CHANNELS)},
                   "eigenloci": [[[float(z.real), float(z.imag)] for z in lam[:, i]]
                                 for i in range(lam.shape[1])]},
    }


def stable_by_simulation(op: dict, threshold: float = 0.02) -> bool:
    """The closed-loop record settled: its low-passed V_E varies by less than ``threshold``
    (relative std) over the second half of the record."""
    return op["ve_osc_second"] < threshold


# --- the study ------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class StabilityTask(CachedTask):
    """One variant at one inspired O2: the closed-loop run and the three identifications."""
    variant: str
    params: Params
    fio2: float
    settings: Settings

    kind = "stability"

    @property
    def label(self) -> str:
        return f"stability {self.variant} {100 * self.fio2:g}% O2"

    def key_material(self) -> dict:
        return {"kind": self.kind, "variant": self.variant, "fio2": self.fio2,
                "params": self.params.to_dict(), "settings": self.settings.to_dict()}

    @property
    def simulated_seconds(self) -> float:
        s = self.settings
        return s.warmup + 3 * (s.settle + s.record)

    def execute(self, context=None) -> dict:
        return analyse(self.params, self.fio2, self.settings)


FIO2_LEVELS = (0.21, 0.12)


def variant_params(changes: dict, base: Params | None = None) -> Params:
    base = base or Params()
    return base.replace(chemoreflex=changes) if changes else base


def _settings(protocol: Protocol) -> Settings:
    return Settings.quick() if protocol.quick else Settings()


def _variants(protocol: Protocol) -> tuple:
    return VARIANTS[:1] if protocol.quick else VARIANTS       # quick: the current parameters


def tasks(protocol: Protocol, options: dict) -> list:
    st = _settings(protocol)
    return [StabilityTask(name, variant_params(ch), fio2, st)
            for name, ch, _ in _variants(protocol) for fio2 in FIO2_LEVELS]


ROW_COLUMNS = [("variant", "variant"), ("fio2_percent", "FiO2 %", 0),
               ("ve", "VE", 2), ("pao2", "PaO2", 1), ("pco2s", "pCO2,s", 1),
               ("delay", "delay s", 1),
               ("co2_dc", "L_CO2(0)", 2), ("co2_fc", "fc CO2 mHz", 2),
               ("co2_pm", "PM CO2 deg", 0), ("co2_gm", "GM CO2", 2),
               ("o2_dc", "L_O2(0)", 2), ("o2_gm", "GM O2", 2),
               ("hr_gm", "GM HR", 2),
               ("mimo_pm", "PM MIMO deg", 0), ("mimo_gm", "GM MIMO", 2),
               ("f180_mhz", "f180 mHz", 1), ("predicted", "predicted"),
               ("ve_osc", "VE osc", 3), ("osc_period", "osc period s", 0),
               ("simulated", "simulated")]


def _mhz(x):
    return None if x is None else 1000.0 * x


def summarize(protocol: Protocol, options: dict, results: list) -> dict:
    rows = []
    for task, res in zip(tasks(protocol, options), results):
        s, m, op = res["siso"], res["mimo"], res["op"]
        rows.append({
            "variant": task.variant, "fio2_percent": 100.0 * task.fio2, "ve": op["ve_l_min"],
            "pao2": op["p_o2_sa_s"], "pco2s": op["p_co2_s"], "delay": op["arterial_delay_s"],
            "co2_dc": s["co2"]["dc"], "co2_fc": _mhz(s["co2"]["f_c"]), "co2_pm": s["co2"]["pm"],
            "co2_gm": s["co2"]["gm"], "o2_dc": s["o2"]["dc"], "o2_gm": s["o2"]["gm"],
            "hr_gm": s["hr_co2"]["gm"], "mimo_pm": m["pm"], "mimo_gm": m["gm"],
            "f180_mhz": _mhz(m["f_180"]),
            "predicted": "stable" if m["stable"] else "UNSTABLE",
            "ve_osc": op["ve_osc_second"], "osc_period": op["ve_osc_period_s"],
            "simulated": "settles" if stable_by_simulation(op) else "oscillates"})
    return {"settings": _settings(protocol).to_dict(), "rows": rows,
            "variants": [{"variant": n, "changes": ch, "what": w}
                         for n, ch, w in _variants(protocol)],
            "results": results}


def text(summary: dict) -> str:
    from .report import table_text
    lines = [f"{TITLE}",
             "(loop broken at the controller input; L = -dY/dU [mmHg/mmHg]; DC = L at f -> 0; "
             "fc crossover; PM phase margin; GM gain margin, > 1 stable; MIMO by the "
             "eigenloci (generalized Nyquist); VE osc = relative std of the breath-averaged "
             "V_E over the second half of the closed-loop record)",
             table_text(summary["rows"], ROW_COLUMNS)]
    for v in summary["variants"]:
        lines.append(f"  {v['variant']}: {v['what']}")
    return "\n".join(lines)


def render(summary: dict, report) -> None:
    from .report import pyplot
    plt = pyplot()
    report.section(TITLE, "Loop gain and margins of the chemoreflex (CO2, O2) and heart-rate "
                   "loops, identified by multisine perturbation of the controller's inputs with "
                   "the loop broken there (see docs/model.md), at rest and at 12 % O2, "
                   "for the current parameters and variants; beside each the closed-loop "
                   "simulation's slow V_E oscillation.")
    report.table("stability_margins", summary["rows"], ROW_COLUMNS)
    res = summary["results"]
    fig, axes = plt.subplots(2, 2, figsize=(12, 9))
    for r, row in zip(res, summary["rows"]):
        if row["variant"] not in ("default", "no smoothing", "co2_span x2"):
            continue
        lab = f"{row['variant']}, {row['fio2_percent']:g}% O2"
        c = res[summary["rows"].index(row)]["curves"]
        f = np.asarray(c["f_hz"])
        z = np.array([complex(*p) for p in c["L_diag"]["co2"]])
        ln, = axes[0, 0].loglog(f, np.abs(z), label=lab)
        axes[1, 0].semilogx(f, np.degrees(np.unwrap(np.angle(z))), color=ln.get_color())
        fl = np.asarray(r["f_lines_hz"])
        zl = np.array([complex(*p) for p in r["lines"]["co2"]["p_co2_s"]])
        axes[0, 0].loglog(fl, np.abs(zl), "o", ms=3, color=ln.get_color())
        for locus in c["eigenloci"]:
            e = np.array([complex(*p) for p in locus])
            axes[0, 1].plot(e.real, e.imag, color=ln.get_color(), lw=0.8)
        axes[1, 1].plot(f, np.abs(z), color=ln.get_color())
    axes[0, 0].axhline(1.0, color="k", lw=0.5)
    axes[0, 0].set(xlabel="f [Hz]", ylabel="|L_CO2|", xlim=(1e-4, 0.1), ylim=(1e-2, 100),
                   title="CO2 loop (others open): gain, dots = measured lines")
    axes[0, 0].legend(fontsize=7)
    axes[1, 0].axhline(-180.0, color="k", lw=0.5)
    axes[1, 0].set(xlabel="f [Hz]", ylabel="phase L_CO2 [deg]", xlim=(1e-4, 0.1),
                   ylim=(-720, 90))
    axes[0, 1].plot([-1], [0], "kx", ms=10)
    axes[0, 1].set(xlim=(-2.5, 1.5), ylim=(-2, 2), xlabel="Re", ylabel="Im",
                   title="Eigenloci of L(jw) (generalized Nyquist), x = -1")
    axes[0, 1].set_aspect("equal")
    axes[1, 1].set(xlabel="f [Hz]", ylabel="|L_CO2|", xlim=(0, 0.05), ylim=(0, 2),
                   title="CO2 loop gain, linear axes")
    fig.tight_layout()
    report.figure("stability_loops", fig, "Loop gain, phase and eigenloci (Nyquist) of the "
                  "chemoreflex loop broken at the controller input")
