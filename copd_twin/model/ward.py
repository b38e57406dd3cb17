"""A ward: the closed loops of N patients advanced together, one compiled call per block kind
and window.

Each patient keeps its own parameters, scenario and block states. A block kind of the whole
ward is a :class:`WardBlock` (:class:`WardSensor`, :class:`WardController`,
:class:`WardActuator`, :class:`WardProcess`): a window of it is one call of its kernel
(:func:`ward_sense` ...), a loop over the patients around the block's own window kernel, the
very function :class:`~copd_twin.model.loop.ClosedLoop` calls, with the same arguments in the
same order (the per-patient values are read from each patient's own block object). So every
patient of a ward equals its scalar loop bit for bit (``test/test_ward.py``); what the ward
saves is what the scalar loop spends in Python per patient and window (four ``advance`` calls,
their input checks, the scenario look-ups). :class:`Ward` runs the four in the loop's order
in-process (the engine of studies, cohorts and the fit); a ward's block node runs one.
With ``threads`` > 1 the window's patients are cut into slices that the ward's threads take
from a queue, one compiled call per slice (the kernels release the GIL): a thread that the
machine's load delays leaves its next slices to the others, where a static partition (numba's
prange) waits for it at the end of every window.

A patient whose block input is not finite is held from that block on for the window (its
``status`` names the block and the field; the scalar loop raises there) while the others go on.

Layout, struct of arrays with the patient axis first: ``signals[topic]`` is (N, fields, n),
``monitors[block]`` (N, series, n), each block state array (N, ...) holding at row p what
``ClosedLoop.states`` holds for that patient (:meth:`Ward.states`). The arrays a step returns
are the ward's buffers, overwritten by the next step (copy what is kept).

A ward needs one time grid (numerics dt, window and history, and the plant tables' length:
the same array shapes); patients of other grids go into wards of their own (:func:`grid_key`).
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import weakref
from typing import Callable, Sequence

import numpy as np

from .actuator import actuator_window
from .block import all_finite
from .controller import controller_window
from .jit import kernel
from .loop import ORDER, STAGES, Trace, check_memory, make_blocks
from .params import Params
from .process import process_window
from .scenario import Scenario
from .sensor import sense_window
from .signals import LOOP

SLICES_PER_THREAD = 4      # slices of a window per thread: a delayed thread's go to the others
_FIELDS = 16        # status = 1 + 16 * block + field: the first non-finite input of a patient


@kernel
def first_bad_row(a):
    """Index of the first row of the 2-D array ``a`` holding a non-finite sample, or -1."""
    for j in range(a.shape[0]):
        if not all_finite(a[j]):
            return j
    return -1


@kernel
def ward_sense(lo, hi, status, gases, sens, sensed):
    """The sensor of patients lo..hi-1 over one window (as ``Sensor.advance`` calls it); a
    patient already held (``status`` != 0) is skipped, one whose input is not finite is held
    with ``status`` naming the field."""
    for p in range(lo, hi):
        if status[p] != 0:
            continue
        g = gases[p]
        bad = first_bad_row(g)
        if bad >= 0:
            status[p] = 1 + bad
            continue
        sense_window(g[0], g[1], g[2], g[3], g[4], g[5], sens[p], sensed[p])


@kernel
def ward_control(lo, hi, dt, n, status, sensed, x_c, osc, ramp, chemo, cflow, hrate, lungs,
                 tab_g, tab_rr, tab_a, tab_c, reflex_every, drive, cmon):
    """The controller of patients lo..hi-1 (``Controller.advance``), as :func:`ward_sense`."""
    for p in range(lo, hi):
        if status[p] != 0:
            continue
        s = sensed[p]
        bad = first_bad_row(s)
        if bad >= 0:
            status[p] = 1 + _FIELDS + bad
            continue
        d = drive[p]
        controller_window(dt, n, x_c[p], s[0], s[1], s[3], s[4], osc[p], ramp[p], chemo[p],
                          cflow[p], hrate[p], lungs[p].V_D, tab_g[p], tab_rr[p], tab_a[p],
                          tab_c[p], reflex_every[p], d[0], d[1], cmon[p])


@kernel
def ward_actuate(lo, hi, t0, dt, n, status, drive, x_a, muscle, lungs, heart, spiro, act,
                 amon):
    """The actuator of patients lo..hi-1 (``Actuator.advance``), as :func:`ward_sense`."""
    for p in range(lo, hi):
        if status[p] != 0:
            continue
        d = drive[p]
        bad = first_bad_row(d)
        if bad >= 0:
            status[p] = 1 + 2 * _FIELDS + bad
            continue
        a = act[p]
        actuator_window(t0, dt, n, x_a[p], d[0], d[1], muscle[p], lungs[p].P_m, heart[p],
                        spiro[p], a[0], a[1], a[2], a[3], a[4], amon[p])


@kernel
def ward_process(lo, hi, t0, dt, n, monitor, status, clamped, act, x_p, ring, meta, ahead,
                 fio2, fico2, met, lungs, blood, circ, transp, cflow, n_sub, brain_every, gases,
                 pmon, ws_q, ws_g, ws_f, ws_k1, ws_k2, ws_y1, ws_m, ws_piv, q_mean, gx, k1, k2,
                 k3, k4, tmp, look):
    """The process of patients lo..hi-1 (``Process.advance``), as :func:`ward_sense`; its
    output, the next window's blood gases, replaces ``gases`` in place."""
    for p in range(lo, hi):
        if status[p] != 0:
            continue
        a = act[p]
        bad = first_bad_row(a)
        if bad >= 0:
            status[p] = 1 + 3 * _FIELDS + bad
            continue
        clamped[p] += process_window(
            t0, dt, n, x_p[p], ring[p], meta[p], ahead[p], a[0], a[2], a[3], a[4], fio2[p],
            fico2[p], met[p], lungs[p], blood[p], circ[p], transp[p], cflow[p], n_sub[p],
            brain_every[p], monitor, gases[p], pmon[p], ws_q[p], ws_g[p], ws_f[p], ws_k1[p],
            ws_k2[p], ws_y1[p], ws_m[p], ws_piv[p], q_mean[p], gx[p], k1[p], k2[p], k3[p],
            k4[p], tmp[p], look[p])


def grid_key(params: Params) -> tuple:
    """Patients of one ward share this: the time grid, the delay history's length and the
    plant tables' (the state and table arrays are stacked over the patients)."""
    nu = params.numerics
    return (params.n_window, nu.dt, int(round(nu.history / nu.dt)),
            len(params.plant_tables.g_t))


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:          # not on Linux
        return os.cpu_count() or 1


def records(groups: Sequence) -> np.ndarray:
    """One Params group (a NamedTuple of floats) per patient as a record array: row p is read
    by the kernels field by field (``lp.E_T``) as the NamedTuple is in the scalar loop, and
    the array is made without compiling anything (a numba typed list of NamedTuples costs
    ~0.5 s of compilation per group type and process)."""
    fields = groups[0]._fields
    a = np.array([tuple(float(v) for v in g) for g in groups],
                 dtype=[(f, np.float64) for f in fields])
    return a.view(np.recarray)     # its rows read by attribute in plain Python too (no JIT)


class Slices:
    """The patients 0..N-1 of a ward cut into slices that ``threads`` threads take from a
    queue, one compiled call per slice (the kernels release the GIL): a thread that the
    machine's load delays leaves its next slices to the others."""

    def __init__(self, n_pat: int, threads: int):
        self.n_pat, self.threads = n_pat, threads
        self._pool = None
        size = -(-n_pat // (SLICES_PER_THREAD * threads))
        self._slices = [(lo, min(lo + size, n_pat)) for lo in range(0, n_pat, size)]

    def run(self, kernel, *args) -> None:
        """kernel(lo, hi, *args) over every slice; returns when all are done."""
        if self.threads == 1:
            kernel(0, self.n_pat, *args)
            return
        if self._pool is None:
            self._pool = cf.ThreadPoolExecutor(self.threads, thread_name_prefix="ward")
            weakref.finalize(self, self._pool.shutdown, wait=False)
        for f in [self._pool.submit(kernel, lo, hi, *args) for lo, hi in self._slices]:
            f.result()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None


class WardBlock:
    """One block kind for every patient of a ward: a window of all of them in one compiled
    call per slice of patients. What a ward's block node runs; :class:`Ward` composes the
    four. ``blocks``: each patient's own block of this kind (its parameters and scenario;
    one grid). Its per-patient values are read from those blocks, so patient p equals its
    scalar block bit for bit.

    :meth:`advance` takes the window's input as one (N, fields, n) array and the patients'
    ``status`` (int64, N: 0 to advance, else held: skipped, as a patient whose input is not
    finite is from here on, its status naming the block and field); it returns the output
    (N, fields, n) and monitors (N, series, n), the block's buffers, valid until the next
    window."""

    kernel = None

    def __init__(self, blocks: Sequence, slices: Slices):
        first = blocks[0]
        self.blocks, self.slices = list(blocks), slices
        self.name, self.monitors = first.name, first.monitors
        self.input_signal, self.output_signal = first.input_signal, first.output_signal
        self.n, self.dt = first.n, first.dt
        n_pat = len(self.blocks)
        self.out = np.zeros((n_pat, len(first.output_names), self.n))
        self.mon = np.zeros((n_pat, len(first.monitors), self.n))

    def __len__(self) -> int:
        return len(self.blocks)

    def records(self, group: str) -> np.ndarray:
        return records([getattr(b.params, group) for b in self.blocks])

    def initial_state(self) -> dict:
        """Every patient's ``initial_state``, stacked on a leading patient axis."""
        n_pat, out = len(self.blocks), {}
        for p, b in enumerate(self.blocks):       # one patient's arrays at a time (the ring)
            for key, arr in b.initial_state().items():
                if p == 0:
                    check_memory(n_pat * arr.nbytes, f"a ward of {n_pat} patients")
                    out[key] = np.empty((n_pat,) + arr.shape, arr.dtype)
                out[key][p] = arr
        return out

    def advance(self, k: int, state: dict, u: np.ndarray, status: np.ndarray) -> tuple:
        self.slices.run(self.kernel, *self.arguments(k, state, u, status))
        return self.out, self.mon

    def arguments(self, k: int, state: dict, u: np.ndarray, status: np.ndarray) -> tuple:
        raise NotImplementedError


class WardSensor(WardBlock):
    kernel = staticmethod(ward_sense)

    def __init__(self, blocks, slices):
        super().__init__(blocks, slices)
        self._sens = self.records("sensor")

    def arguments(self, k, state, u, status):
        return status, u, self._sens, self.out


class WardController(WardBlock):
    kernel = staticmethod(ward_control)

    def __init__(self, blocks, slices):
        super().__init__(blocks, slices)
        self._groups = tuple(self.records(g) for g in ("oscillator", "ramp", "chemoreflex",
                                                       "cerebral_flow", "heart_rate", "lungs"))
        self._tables = tuple(np.stack([b._tables[j] for b in self.blocks]) for j in range(4))
        self._every = np.array([b._every for b in self.blocks], dtype=np.int64)

    def arguments(self, k, state, u, status):
        return (self.dt, self.n, status, u, state["x"], *self._groups, *self._tables,
                self._every, self.out, self.mon)


class WardActuator(WardBlock):
    kernel = staticmethod(ward_actuate)

    def __init__(self, blocks, slices):
        super().__init__(blocks, slices)
        self._groups = tuple(self.records(g) for g in ("muscle", "lungs", "heart"))
        self._spiro = records([b.scenario.spirometry for b in self.blocks])

    def arguments(self, k, state, u, status):
        return (k * self.n * self.dt, self.dt, self.n, status, u, state["x"], *self._groups,
                self._spiro, self.out, self.mon)


class WardProcess(WardBlock):
    """The process of every patient; its output, the next window's blood gases, is its state's
    ``gases`` (updated in place: the array :meth:`advance` returns)."""
    kernel = staticmethod(ward_process)

    def __init__(self, blocks, slices):
        super().__init__(blocks, slices)
        n_pat, n = len(self.blocks), self.n
        self._groups = tuple(self.records(g) for g in ("lungs", "blood", "circulation",
                                                       "transport", "cerebral_flow"))
        self._n_sub = np.array([b._n_sub for b in self.blocks], dtype=np.int64)
        self._brain_every = np.array([b._brain_every for b in self.blocks], dtype=np.int64)
        # the process's scratch: per patient, as each Process holds its own
        ws = [(b._ws.q, b._ws.g, b._ws.f, b._ws.k1, b._ws.k2, b._ws.y1, b._ws.m, b._ws.piv,
               *b._scratch) for b in self.blocks]
        self._scratch = [np.stack([w[j] for w in ws]) for j in range(len(ws[0]))]
        self.clamped_lookups = np.zeros(n_pat, dtype=np.int64)
        self.monitoring = True     # False: the process monitors are not computed
        self._no_mon = np.empty((n_pat, len(self.monitors), 0))
        self._inputs = {name: np.empty((n_pat, n)) for name in ("fio2", "fico2", "met")}
        # the scenario inputs: a constant scenario's once, the others' every window, each
        # distinct scenario evaluated once for all its patients
        self._varying = {}
        for p, b in enumerate(self.blocks):
            sc = b.scenario
            if all(len(steps) == 1 for steps in (sc.fio2, sc.fico2, sc.metabolism)):
                self._fill_inputs(sc, [p], np.zeros(n))
            else:
                self._varying.setdefault(sc, []).append(p)
        self._varying = {sc: np.array(idx) for sc, idx in self._varying.items()}

    def _fill_inputs(self, s: Scenario, idx, t: np.ndarray) -> None:
        self._inputs["fio2"][idx] = s.fio2_at(t)
        self._inputs["fico2"][idx] = s.fico2_at(t)
        self._inputs["met"][idx] = s.metabolism_at(t)

    def arguments(self, k, state, u, status):
        n, dt = self.n, self.dt
        if self._varying:
            t = (k * n + np.arange(n)) * dt                    # Block.window_times
            for sc, idx in self._varying.items():
                self._fill_inputs(sc, idx, t)
        return (k * n * dt, dt, n, self.monitoring, status, self.clamped_lookups, u,
                state["x"], state["ring"], state["ring_meta"], state["ahead"],
                self._inputs["fio2"], self._inputs["fico2"], self._inputs["met"],
                *self._groups, self._n_sub, self._brain_every, state["gases"],
                self.mon if self.monitoring else self._no_mon, *self._scratch)

    def advance(self, k, state, u, status):
        super().advance(k, state, u, status)
        return state["gases"], self.mon        # mon left as it was when not monitoring


STAGE_CLASSES = {"sensor": WardSensor, "controller": WardController, "actuator": WardActuator,
                 "process": WardProcess}


class Ward:
    """N patients' closed loops, advanced one window at a time: each block kind in one
    compiled call (:class:`WardBlock`), in the loop's order.

    ``patients``: (Params, Scenario) pairs (a bare Params: the default scenario). ``threads``:
    how many threads share the patients (None: one per core of this process)."""

    ORDER = ORDER

    def __init__(self, patients: Sequence, threads: int | None = None):
        pairs = [(p, Scenario()) if isinstance(p, Params) else (p[0], p[1] or Scenario())
                 for p in patients]
        if not pairs:
            raise ValueError("a ward needs at least one patient")
        keys = {grid_key(p) for p, _ in pairs}
        if len(keys) != 1:
            raise ValueError(f"the patients of a ward need one grid_key (numerics dt, window, "
                             f"history, plant-table length); got {len(keys)}: one ward each")
        self.params = [p for p, _ in pairs]
        self.scenarios = [s for _, s in pairs]
        self.threads = max(1, min(len(pairs), _cores() if threads is None else int(threads)))
        self._slices = Slices(len(pairs), self.threads)
        blocks = [make_blocks(p, s) for p, s in pairs]
        self.layout = dict(blocks[0])     # what every patient's blocks declare (names, monitors)
        self.stages = {name: STAGE_CLASSES[name]([blk[name] for blk in blocks], self._slices)
                       for name in ORDER}
        self._state = {name: st.initial_state() for name, st in self.stages.items()}
        first = self.params[0]
        self.dt = first.numerics.dt
        self.n = self.stages["process"].n
        self.k = 0
        self._status = np.zeros(len(pairs), dtype=np.int64)
        self._gases = np.zeros_like(self._state["process"]["gases"])
        self._out = {"signals": {}, "monitors": {}}

    @property
    def monitoring(self) -> bool:
        return self.stages["process"].monitoring

    @monitoring.setter
    def monitoring(self, on: bool) -> None:
        self.stages["process"].monitoring = bool(on)

    @property
    def clamped_lookups(self) -> np.ndarray:
        return self.stages["process"].clamped_lookups

    # --- the ward ----------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.params)

    @property
    def t(self) -> float:
        return self.k * self.n * self.dt

    def states(self, p: int) -> dict:
        """Patient p's block states, ``ClosedLoop.states``' layout (views: writes go to the
        ward)."""
        return {name: {key: arr[p] for key, arr in self._state[name].items()}
                for name in ORDER}

    def step(self) -> dict:
        """Advance every patient one window; return the signals and monitors of it
        ({"signals": {topic: (N, fields, n)}, "monitors": {block: (N, series, n)}}: the
        ward's buffers, valid until the next step). The blood gases are those the sensor
        read, as in ``ClosedLoop.step``."""
        self._window(keep_gases=True)
        return self._out

    def _window(self, keep_gases: bool) -> None:
        status = self._status
        status[:] = 0
        value = self._state["process"]["gases"]
        if keep_gases:                       # the process overwrites them with the next ones
            np.copyto(self._gases, value)
        sig, mon = self._out["signals"], self._out["monitors"]
        for (topic, name) in STAGES:
            sig[topic] = self._gases if topic == LOOP[0].topic else value
            value, mon[name] = self.stages[name].advance(self.k, self._state[name], value,
                                                         status)
        self.k += 1
        if status.any():
            raise ValueError(self._failure())

    def close(self) -> None:
        """Stop the ward's threads (they stop with the ward anyway)."""
        self._slices.close()

    def _failure(self) -> str:
        """The scalar loop's message for each patient whose block input was not finite."""
        lines = []
        for p in np.flatnonzero(self._status):
            code = int(self._status[p]) - 1
            block = ORDER[code // _FIELDS]
            field = LOOP[code // _FIELDS].fields[code % _FIELDS][0]
            lines.append(f"patient {p}: {block}: input '{field}' is not finite")
        return "; ".join(lines)

    def patient(self, res: dict, p: int) -> dict:
        """Patient p's part of a :meth:`step` result, in ``ClosedLoop.step``'s layout."""
        return {"signals": {sig.topic: {f[0]: res["signals"][sig.topic][p, j]
                                        for j, f in enumerate(sig.fields)} for sig in LOOP},
                "monitors": {name: res["monitors"][name][p] for name in ORDER}}

    def run(self, duration: float | None = None, record: bool = True,
            progress: Callable[[float], None] | None = None) -> list | None:
        """Run every patient ``duration`` s (default: the scenarios' common duration); return
        one :class:`~copd_twin.model.loop.Trace` per patient (as ``ClosedLoop.run``)."""
        if duration is None:
            durations = {s.duration for s in self.scenarios}
            if len(durations) != 1:
                raise ValueError("the patients' scenarios last differently: give a duration")
            duration = durations.pop()
        n, dt, n_pat = self.n, self.dt, len(self)
        n_windows = int(round(duration / (n * dt)))
        total = n_windows * n
        if record:
            rows = sum(len(b.monitors) for b in self.layout.values())
            rows += sum(len(sig.fields) for sig in LOOP)
            check_memory(n_pat * total * rows * 8,
                         f"recording {duration:g} s of {n_pat} patients at dt = {dt:g} s")
            mons = {name: np.empty((n_pat, len(b.monitors), total))
                    for name, b in self.layout.items()}
            sigs = {sig.topic: np.empty((n_pat, len(sig.fields), total)) for sig in LOOP}
        self.monitoring = record
        try:
            for w in range(n_windows):
                self._window(keep_gases=record)
                if record:
                    cols = slice(w * n, (w + 1) * n)
                    for name in mons:
                        mons[name][:, :, cols] = self._out["monitors"][name]
                    for topic in sigs:
                        sigs[topic][:, :, cols] = self._out["signals"][topic]
                if progress:
                    progress(self.t)
        finally:
            self.monitoring = True
        if not record:
            return None
        t = (self.k - n_windows) * n * dt + np.arange(total) * dt
        units = {b.name: dict(b.monitors) for b in self.layout.values()}
        traces = []
        for p in range(n_pat):
            series = {name: dict(zip(b.monitor_names, mons[name][p]))
                      for name, b in self.layout.items()}
            series["signals"] = {f[0]: sigs[sig.topic][p, j] for sig in LOOP
                                 for j, f in enumerate(sig.fields)}
            traces.append(Trace(dt, t, series, units))
        return traces


