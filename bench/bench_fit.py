"""Benchmark of the fits: a spirometry fit must take under 10 s on this machine (issue).

Makes synthetic recordings with the twin (full 70 s protocol, realistic noise), then times
``fit_spirometry`` end to end (initial guess, warm-started manoeuvres, cache refreshes,
intervals) and prints the recovery error of every parameter. The first fit of the process also
pays for loading the numba kernels and the healthy twin's reference manoeuvre ("cold"); the
median of the next ones is the steady cost. ``--resting`` adds one resting vital-sign fit.

    .venv/bin/python bench/bench_fit.py [--repeat 3] [--resting]
"""

import argparse
import statistics
import time

from copd_twin.fit.spirometry import fit_spirometry
from copd_twin.fit.synthetic import PatientPhase, spirometry_recording, vital_signs_recording
from copd_twin.model.params import Params

CASES = (
    ("copd-all lungs, volume-time + TLC/RV/FRC", {"alpha": 0.205, "E_T": 2.75, "V_0": 1.06},
     "volume-time", ("tlc", "rv", "frc")),
    ("severe obstruction, flow-volume + TLC/RV/FRC", {"alpha": 0.6, "E_T": 2.5, "V_0": 0.0},
     "flow-volume", ("tlc", "rv", "frc")),
    ("emphysema, volume-time, no static volumes", {"alpha": 0.0, "E_T": 2.75, "V_0": 1.06},
     "volume-time", ()),
)
TARGET_S = 10.0


def report(fit, lungs):
    for name, e in fit.result.estimates.items():
        true = lungs[name.split(".")[1]]
        err = e.value - true
        rel = f"{100 * err / true:+6.2f} %" if true else f"{err:+.4f} (abs)"
        flag = "" if e.identifiable else "  NOT IDENTIFIABLE"
        print(f"    {name:<12} true {true:7.4f}  fit {e.value:7.4f} [{e.lo:.4f}, {e.hi:.4f}]"
              f"  error {rel}{flag}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="timed fits per case after the first")
    ap.add_argument("--resting", action="store_true", help="also time a resting fit")
    args = ap.parse_args()
    worst = 0.0
    for i, (label, lungs, kind, static) in enumerate(CASES):
        data = spirometry_recording(Params().replace(lungs=lungs), kind=kind, static=static,
                                    seed=11 + i)
        times = []
        for r in range(args.repeat + (1 if i == 0 else 0)):
            t = time.perf_counter()
            fit = fit_spirometry(data)
            times.append(time.perf_counter() - t)
        cold = times.pop(0) if i == 0 else None
        med = statistics.median(times)
        worst = max(worst, max(times), cold or 0.0)
        print(f"{label}: median {med:.2f} s over {len(times)} fits"
              + (f", first (cold) {cold:.2f} s" if cold is not None else "")
              + f"; {fit.result.extra['forward_runs']} manoeuvres, s2 {fit.result.s2:.2f}")
        report(fit, lungs)
        print(f"    {fit.gold['text']}")
    print(f"slowest spirometry fit {worst:.2f} s: "
          f"{'OK' if worst < TARGET_S else 'SLOWER THAN'} target {TARGET_S:g} s")
    if args.resting:
        from copd_twin.fit.resting import fit_resting
        p = Params().replace(circulation={"R_pa": 0.30}, heart_rate={"H_c": 60.0})
        data = vital_signs_recording([PatientPhase(0.0, p)], duration=300.0, seed=5)
        t = time.perf_counter()
        res = fit_resting(data)
        print(f"resting fit (300 s of room-air vital signs): {time.perf_counter() - t:.1f} s, "
              f"{res.result.extra['model_runs']} model runs, "
              f"{res.result.extra['simulated_s']:.0f} s simulated")
        report(res.result and res, {"R_pa": 0.30, "H_c": 60.0, "co2_span": 9.14,
                                     "o2_gain": 0.75})


if __name__ == "__main__":
    main()
