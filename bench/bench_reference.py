"""Composed loop vs monolithic reference: agreement of TPSS / spirometry metrics and timing.

    PYTHONPATH=. python3 bench/bench_reference.py [--preset healthy] [--duration 700]
        [--last 200] [--dt 1e-3] [--rtol 1e-7] [--stiffness]

Prints each TPSS metric of both solvers and their relative difference, the same for the
spirometry metrics, wall times, the reference's step statistics and (``--stiffness``) the most
negative eigenvalue of the circulation Jacobian along the reference run (DOPRI5 is stable for
h |lambda| below about 3.3).
"""

import argparse
import time

import numpy as np

from copd_twin.model import circulation as cv
from copd_twin.measures.tpss import tpss
from copd_twin.measures.spirometry import spirometry
from copd_twin.model.config import load_params
from copd_twin.model.loop import ClosedLoop
from copd_twin.model.reference import reference_run
from copd_twin.model.scenario import Scenario, spirometry_test


def _table(a: dict, b: dict) -> float:
    worst = 0.0
    for k in a:
        if not isinstance(a[k], float):
            continue
        rel = (a[k] - b[k]) / b[k] if b[k] else 0.0
        worst = max(worst, abs(rel))
        print(f"  {k:38s} {a[k]:12.5f} {b[k]:12.5f} {100 * rel:+9.4f} %")
    return worst


def _stiffness(trace, params, t_span=5.0) -> float:
    """Most negative real eigenvalue [1/s] of the circulation Jacobian over the last t_span s."""
    w = trace.window(trace.t[-1] - t_span)
    ys = np.array([w[f"process.{k}"] for k in cv.CV_STATES])
    q, g, m = np.zeros(6), np.zeros(6), np.zeros((6, 6))
    lam = np.inf
    for i in range(ys.shape[1]):
        e_lv, e_rv, tau = w["signals.e_lv"][i], w["signals.e_rv"][i], w["signals.vasodilation"][i]
        cv.cv_flows(ys[:, i].copy(), e_lv, e_rv, tau, params.circulation, q, g)
        cv._stage_matrix(g, e_lv, e_rv, 1.0, params.circulation, m)     # m = I - J
        lam = min(lam, np.linalg.eigvals(np.eye(6) - m).real.min())
    return lam


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="healthy")
    ap.add_argument("--duration", type=float, default=700.0)
    ap.add_argument("--last", type=float, default=200.0)
    ap.add_argument("--dt", type=float, default=None, help="grid step [s] of both solvers")
    ap.add_argument("--rtol", type=float, default=1e-7)
    ap.add_argument("--stiffness", action="store_true")
    a = ap.parse_args()
    params = load_params(a.preset)
    if a.dt:
        params = params.replace(numerics={"dt": a.dt})
    reference_run(params, Scenario(duration=1.0))                     # compile / load cache

    sc = Scenario(duration=a.duration)
    t0 = time.perf_counter()
    composed = ClosedLoop(params, sc).run()
    t_loop = time.perf_counter() - t0
    t0 = time.perf_counter()
    trace = reference_run(params, sc, rtol=a.rtol, record_from=a.duration - a.last - 5.0)
    t_ref = time.perf_counter() - t0
    print(f"TPSS, preset {a.preset}, {a.duration:g} s, last {a.last:g} s, "
          f"dt {params.numerics.dt:g} s (composed | reference | composed/reference - 1)")
    worst = _table(tpss(composed, a.last), tpss(trace, a.last))
    print(f"  worst |relative difference| {100 * worst:.4f} %")
    print(f"  wall: composed {t_loop:.1f} s, reference {t_ref:.1f} s; solver {trace.solver}")
    if a.stiffness:
        lam = _stiffness(trace, params)
        print(f"  most negative CV eigenvalue {lam:.0f} 1/s: h lambda = {lam * params.numerics.dt:.2f}"
              " at h = dt (DOPRI5 real stability limit about -3.3)")

    t0 = time.perf_counter()
    s_loop = spirometry(ClosedLoop(params, spirometry_test()).run())
    t_loop = time.perf_counter() - t0
    t0 = time.perf_counter()
    s_ref = spirometry(reference_run(params, spirometry_test(), rtol=a.rtol))
    t_ref = time.perf_counter() - t0
    print(f"spirometry, preset {a.preset}")
    worst = _table(s_loop, s_ref)
    print(f"  worst |relative difference| {100 * worst:.4f} %")
    print(f"  wall: composed {t_loop:.1f} s, reference {t_ref:.1f} s")


if __name__ == "__main__":
    main()
