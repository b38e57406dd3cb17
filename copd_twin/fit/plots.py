"""Figures of the fits (matplotlib, Agg backend: files only, no display needed)."""

from __future__ import annotations

import numpy as np


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _estimate_text(result) -> str:
    lines = []
    for name, e in result.estimates.items():
        flag = "" if e.identifiable else "  (not identifiable)"
        lines.append(f"{name} = {e.value:.3g} [{e.lo:.3g}, {e.hi:.3g}] {e.unit}{flag}")
    return "\n".join(lines)


def spirometry_figure(fit, path) -> None:
    """Measured vs fitted (and healthy twin): volume-time and flow-volume panels, PNG."""
    plt = _pyplot()
    data, fitted, ref = fit.data, fit.fitted, fit.reference
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 5.4))
    exp = data.expiration()
    if exp is not None:
        t, e = exp
        ax1.plot(t, e, ".", ms=2, color="0.4", label="measured")
        # flow of the measured curve: derivative of the volume smoothed over 50 ms
        if data.kind != "flow-volume" and t.size > 10:
            dtm = np.median(np.diff(t))
            k = max(1, int(round(0.1 / dtm)))
            es = np.convolve(e, np.ones(k) / k, mode="same")
            ax2.plot(es[k:-k], np.gradient(es, t)[k:-k], ".", ms=2, color="0.4",
                     label="measured (d volume / dt)")
    else:
        ax2.plot(data.volume, data.flow, ".", ms=2, color="0.4", label="measured")
    ax1.plot(fitted.t, fitted.expired, "C3", lw=1.8, label="fitted twin")
    ax1.plot(ref.t, ref.expired, "C0--", lw=1.2, label="healthy twin (predicted)")
    ax1.axvline(1.0, color="0.7", lw=0.8)
    ax1.set_xlabel("time from start of forced expiration [s]")
    ax1.set_ylabel("volume exhaled [L]")
    ax1.set_xlim(0, min(fitted.t[-1], 10.0))
    ax1.legend(loc="lower right", fontsize=8)
    ax1.set_title("volume-time")
    ax2.plot(fitted.expired, fitted.flow, "C3", lw=1.8, label="fitted twin")
    ax2.plot(ref.expired, ref.flow, "C0--", lw=1.2, label="healthy twin (predicted)")
    ax2.set_xlabel("volume exhaled [L]")
    ax2.set_ylabel("expiratory flow [L/s]")
    ax2.set_ylim(bottom=0)
    ax2.legend(loc="upper right", fontsize=8)
    ax2.set_title("flow-volume")
    m = fitted.metrics()
    fig.text(0.5, 0.01, _estimate_text(fit.result).replace("\n", ";   ")
             + f"\nFEV1/FVC (fit) {m['fev1_fvc']:.2f};   " + fit.gold["text"],
             ha="center", va="bottom", fontsize=8, bbox=dict(fc="white", ec="0.8"))
    fig.suptitle(f"Spirometry fit: {data.source or 'recording'}", fontsize=10)
    fig.tight_layout(rect=(0, 0.09, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def resting_figure(fit, path) -> None:
    """Measured window means with their intervals against the fitted twin's, one panel per
    signal, PNG."""
    plt = _pyplot()
    signals = list(dict.fromkeys(w.signal for w in fit.windows))
    fig, axes = plt.subplots(len(signals), 1, figsize=(9, 1.9 * len(signals) + 0.6),
                             sharex=True, squeeze=False)
    data = fit.data
    units = {w.signal: w.unit for w in fit.windows}
    for ax, sig in zip(axes[:, 0], signals):
        ax.plot(data.t, data.signals[sig], ".", ms=1.5, color="0.75", label="samples")
        for w, pred in zip(fit.windows, fit.predicted):
            if w.signal != sig:
                continue
            mid = 0.5 * (w.t_from + w.t_to)
            ax.errorbar(mid, w.mean, yerr=1.96 * w.se, fmt="o", color="0.2", ms=3)
            ax.hlines(pred, w.t_from, w.t_to, color="C3", lw=2)
        ax.set_ylabel(f"{sig}\n[{units[sig]}]", fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    axes[0, 0].set_title("window means: measured (dots, 95 % interval) and fitted twin (red)",
                         fontsize=9)
    fig.text(0.99, 0.995, _estimate_text(fit.result), ha="right", va="top", fontsize=7)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    fig.savefig(path, dpi=120)
    plt.close(fig)
