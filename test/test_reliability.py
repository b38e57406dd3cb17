"""Reliability of the distributed twin: supervision and restarts, liveness, recording safety.

Each test is one launch (start-up of 6 processes is 5-10 s on 2 cores), kept short. Faults
are injected when the run has reached a stated point (a block's checkpoint at window k, a file
holding data), never after a guessed time: see waiting.py.
"""
import json
import os
import re
import signal
import subprocess
import textwrap
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

import yaml

from conftest import REPO_ROOT, run_python
from recordings import complete_windows, flushed_windows, read_partial
from twin_runs import COPD_TWIN, children_of, compare_with_in_process, read_bag
from waiting import finish, scaled, wait_for_line, wait_until


def node_pid(launcher_pid, name):
    pids = [pid for pid, cmd in children_of(launcher_pid).items() if f'{name}_node' in cmd]
    assert len(pids) == 1, children_of(launcher_pid)
    return pids[0]


def killed_and_restarting(name: str) -> str:
    """The launcher's line for node ``name`` killed -9, restarted the first time."""
    from copd_twin.launch import restart_delay
    return f'{name} died (exit status killed by SIGKILL); restarting in {restart_delay(0):g} s'


def start(env, *args):
    """`copd-twin launch ARGS --no-viz` in the background (its output read by waiting.py)."""
    return subprocess.Popen([COPD_TWIN, 'launch', *args, '--no-viz'], env=env, cwd=REPO_ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            stdin=subprocess.DEVNULL)


def checkpoint_window(path):
    """Next window of a block checkpoint (None while unreadable: it is replaced atomically,
    so this only happens before the first one)."""
    from copd_twin.nodes.checkpoint import next_window
    return next_window(path)


def wait_for_window(path, k, timeout=60):
    """Wait until the block checkpoint ``path`` says window k has been advanced."""
    def reached():
        got = checkpoint_window(path)
        return got if got is not None and got >= k else None
    return wait_until(reached, timeout, f'{path} reaching window {k}')


def checkpoint_file(launcher_pid, name):
    """The checkpoint a running launch's node ``name`` writes (from its parameter file)."""
    cmd = children_of(launcher_pid)[node_pid(launcher_pid, name)].split()
    for i, arg in enumerate(cmd[:-1]):          # config/<name>.yaml, then the launch's own
        if arg == '--params-file':
            params = yaml.safe_load(Path(cmd[i + 1]).read_text()) or {}
            params = next(iter(params.values()), {}).get('ros__parameters', {})
            if 'checkpoint_dir' in params:
                from copd_twin.nodes.checkpoint import checkpoint_path
                return checkpoint_path(params['checkpoint_dir'], name)
    raise AssertionError(f'no checkpoint_dir for {name} in the parameter files of {cmd}')


def wait_for_sim_time(proc, t, block='controller'):
    """Wait until the launch's ``block`` has advanced the window ending at sim time t (s)."""
    wait_for_window(checkpoint_file(proc.pid, block), int(t))


# --- 1. supervision: kill -9 of every block once, the run equals ClosedLoop ----------------------
def test_kill9_of_each_block_restarts_from_checkpoint_and_equals_in_process(ros_env, tmp_path):
    from copd_twin.model.config import load_params, load_scenario
    bag = tmp_path / 'killed.mcap'
    n = 200
    proc = start(ros_env, '--duration', str(n), '--mode', 'lockstep', '--record', str(bag))
    try:
        wait_for_line(proc, r'running \d+ windows', 60)
        wait_for_sim_time(proc, 2, 'sensor')
        killed_at = {}
        for name in ('sensor', 'controller', 'actuator', 'process'):
            os.kill(node_pid(proc.pid, name), signal.SIGKILL)
            line = wait_for_line(proc, rf'\[{name}\] .*restored from .*next window', 60)[-1]
            m = re.search(r'restored from (\S+): next window (\d+)', line)
            killed_at[name] = int(m.group(2))
            # the restarted block takes part again: 10 more windows before the next kill (in
            # 90 s: time for one fresh start if it does not rejoin, block_node.RESTART_STALL)
            wait_for_window(m.group(1), killed_at[name] + 10, 90)
    finally:
        out = finish(proc, 180)
    assert proc.returncode == 0, out
    for name in ('sensor', 'controller', 'actuator', 'process'):
        assert killed_and_restarting(name) in out, out
        assert f'restarted {name} (restart 1 of 3)' in out, out
    assert f'done: {n} s sim' in out, out
    assert len(set(killed_at.values())) == 4, killed_at     # killed at different windows
    windows, other = read_bag(bag)              # read_bag fails on a window recorded twice
    bad = compare_with_in_process(windows, load_params('healthy'), load_scenario(None), n)
    assert not bad, '\n'.join(bad[:20])
    clock = [m.clock.sec + m.clock.nanosec * 1e-9 for _, m in other['/clock']]
    assert clock[-1] == float(n) and np.all(np.diff(clock) > 0)
    print(f'kill -9 of 4 blocks in a {n} s lockstep run: restored at windows {killed_at}')


def test_kill9_of_the_coordinator_restarts_it_and_the_run_equals_in_process(ros_env, tmp_path):
    """The coordinator killed -9 mid-run in lockstep: restarted from its checkpoint, it
    re-publishes the clock, gets the windows sent while it was down re-sent, and the run
    completes bit-identical to an uninterrupted in-process ClosedLoop."""
    from copd_twin.model.config import load_params, load_scenario
    bag = tmp_path / 'coordinator.mcap'
    n = 60
    proc = start(ros_env, '--duration', str(n), '--mode', 'lockstep', '--record', str(bag))
    try:
        wait_for_line(proc, r'running \d+ windows', 60)
        wait_for_sim_time(proc, 5, 'process')
        os.kill(node_pid(proc.pid, 'clock'), signal.SIGKILL)
        line = wait_for_line(proc, r'\[clock\] .*restored from .*windows done', 60)[-1]
        done_at = int(re.search(r'windows done (\d+) of', line).group(1))
    finally:
        out = finish(proc, 120)
    assert proc.returncode == 0, out
    assert killed_and_restarting('clock') in out, out
    assert 'restarted clock (restart 1 of 3)' in out, out
    assert f'done: {n} s sim' in out and 5 <= done_at < n, out
    windows, other = read_bag(bag)              # read_bag fails on a window recorded twice
    bad = compare_with_in_process(windows, load_params('healthy'), load_scenario(None), n)
    assert not bad, '\n'.join(bad[:20])
    clock = [m.clock.sec + m.clock.nanosec * 1e-9 for _, m in other['/clock']]
    assert clock[-1] == float(n) and np.all(np.diff(clock) > 0)
    # every window's clock, once, but those the killed coordinator took along unsent (a
    # recorder behind it under load), which the recorder reports as a gap
    lost = [(float(a), float(b)) for a, b in
            re.findall(r'/clock (\S+)-(\S+) s never arrived', out)]
    assert clock == [float(k) for k in range(n + 1)
                     if not any(a <= k <= b for a, b in lost)], (lost, out[-3000:])
    print(f'kill -9 of the coordinator in a {n} s lockstep run: restored at window {done_at}')


def test_kill9_of_the_coordinator_in_realtime_resumes_at_wall_time(ros_env, tmp_path):
    """Realtime: the restarted coordinator's clock resumes at wall time x rate; the windows
    that passed while it was down are reported late, then computed, none skipped."""
    from copd_twin.model.config import load_params, load_scenario
    bag = tmp_path / 'coordinator-rt.mcap'
    n = 30
    proc = start(ros_env, '--duration', str(n), '--mode', 'realtime', '--rate', '2',
                 '--record', str(bag))
    try:
        wait_for_line(proc, r'running \d+ windows', 60)
        wait_for_sim_time(proc, 4, 'process')
        os.kill(node_pid(proc.pid, 'clock'), signal.SIGKILL)
        wait_for_line(proc, r'\[clock\] .*restored from .*windows done', 60)
    finally:
        out = finish(proc, 120)
    assert proc.returncode == 0 and f'done: {n} s sim' in out, out
    assert 'not delivered by its deadline' in out and 'after its deadline' in out, out
    windows, _ = read_bag(bag)
    bad = compare_with_in_process(windows, load_params('healthy'), load_scenario(None), n)
    assert not bad, '\n'.join(bad[:20])


# --- 2. liveness: SIGSTOP of a block is reported, the realtime twin keeps running, recovers -----
def test_sigstopped_block_is_reported_missing_and_the_run_recovers(ros_env, tmp_path):
    from copd_twin.model.config import load_params, load_scenario
    bag = tmp_path / 'stopped.mcap'
    n = 40
    proc = start(ros_env, '--duration', str(n), '--mode', 'realtime', '--rate', '4',
                 '--record', str(bag))
    try:
        wait_for_line(proc, r'running \d+ windows', 60)
        wait_for_sim_time(proc, 8)
        victim = node_pid(proc.pid, 'controller')
        os.kill(victim, signal.SIGSTOP)
        try:   # held stopped until the coordinator has seen it (by then windows are late)
            wait_for_line(proc, r'\[clock\] .*controller missing', 60)
        finally:
            os.kill(victim, signal.SIGCONT)
        wait_for_line(proc, r'\[clock\] .*controller is back', 60)
    finally:
        out = finish(proc, 120)
    assert proc.returncode == 0, out
    assert 'died' not in out and 'Traceback' not in out, out
    windows, other = read_bag(bag)
    # on /diagnostics: missing (WARN, outputs stale), then back; late windows, none skipped
    messages = [(s.level, s.message, {kv.key: kv.value for kv in s.values})
                for _, arr in other['/diagnostics'] for s in arr.status if s.name == '/clock']
    missing = [m for m in messages if 'controller missing' in m[1]]
    assert missing and missing[0][0] == 1 and 'stale' in missing[0][1], messages[-5:]
    assert any(v.get('stale') == 'controller' for _, _, v in messages)
    assert any('controller is back' in m for _, m, _ in messages)
    assert int(messages[-1][2]['late.controller']) > 0 and messages[-1][2]['stale'] == ''
    bad = compare_with_in_process(windows, load_params('healthy'), load_scenario(None), n)
    assert not bad, '\n'.join(bad[:20])
    print(f'SIGSTOP of the controller until reported missing, realtime x4: late windows '
          f'{messages[-1][2]["late.controller"]}')


# --- 3. configuration errors through `copd-twin launch`: one line, file, key, range -----------
BAD_CONFIG = textwrap.dedent('''
    import contextlib, io, json, sys
    from copd_twin.launch import main
    d = sys.argv[1]
    files = {"syntax.yaml": "lungs:\\n  R: [1, 2\\n", "key.yaml": "lungs:\\n  Rx: 2.0\\n",
             "value.yaml": "lungs:\\n  R: -3.0\\n", "scen.yaml": "duration: -4\\n"}
    for name, text in files.items():
        open(f"{d}/{name}", "w").write(text)
    out = []
    for args in (["--preset", f"{d}/syntax.yaml"], ["--preset", f"{d}/key.yaml"],
                 ["--preset", f"{d}/value.yaml"], ["--scenario", f"{d}/scen.yaml"],
                 ["--preset", "nope"], ["--scenario", "nope"], ["--max-restarts", "-1"]):
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            code = main(["launch", *args, "--no-viz"])
        out.append([code, err.getvalue()])
    print(json.dumps(out))
''')


def test_launch_refuses_invalid_config_files_in_one_line(ros_env, venv_python, tmp_path):
    res = run_python(venv_python, BAD_CONFIG, ros_env, 120, (str(tmp_path),))
    assert res.returncode == 0, res.stderr
    results = json.loads(res.stdout.strip().splitlines()[-1])
    expected = (
        [f'{tmp_path}/syntax.yaml: invalid YAML'],
        [f'{tmp_path}/key.yaml: lungs.Rx is not a parameter', 'known in lungs:', 'E_T'],
        [f'{tmp_path}/value.yaml: lungs.R = -3 is outside the allowed range (0, inf]'],
        [f'{tmp_path}/scen.yaml: scenario.duration must be positive'],
        ["unknown preset 'nope' (valid: ", 'healthy', 'emphysema'],
        ["unknown scenario 'nope' (valid: ", 'rest'],
        ['--max-restarts must be >= 0'])
    for (code, err), parts in zip(results, expected):
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1, (code, err)
        assert lines[0].startswith('copd-twin launch: error: '), err
        assert all(p in lines[0] for p in parts), (parts, err)


# --- 4. recording safety: kill -9 of the recorder ---------------------------------------------
def test_kill9_of_the_recorder_leaves_a_readable_file_and_recording_goes_on(ros_env,
                                                                           tmp_path):
    from copd_twin.model.config import load_params, load_scenario
    bag = tmp_path / 'r.mcap'
    n, rate = 40, 2.0
    proc = start(ros_env, '--duration', str(n), '--mode', 'realtime', '--rate', str(rate),
                 '--record', str(bag))
    try:
        wait_for_line(proc, r'running \d+ windows', 60)
        # killed once it has flushed a few complete windows to disk: those must survive
        k_flushed = wait_until(lambda: flushed_windows(str(bag) + '.part') >= 4, 60,
                               'the recorder flushing 4 windows')
        os.kill(node_pid(proc.pid, 'recorder'), signal.SIGKILL)
    finally:
        out = finish(proc, 120)
    assert proc.returncode == 0, out                 # the twin survived the recorder crash
    assert killed_and_restarting('recorder') in out, out
    assert f'recording continues in {tmp_path}/r.1.mcap' in out, out
    # the crashed segment: readable record by record up to its last flush
    part, ended = read_partial(str(bag) + '.part')
    assert ended is not None and not bag.exists()
    k_part = complete_windows(part)
    assert k_part >= k_flushed, (k_part, k_flushed, out)     # nothing flushed was lost
    # the new segment: a complete bag, from when the recorder was back to the end
    seg, _ = read_bag(tmp_path / 'r.1.mcap')
    first = min(seg['/sensed_gases'])
    assert max(seg['/sensed_gases']) == n - 1
    merged = defaultdict(dict)
    for w in (part, seg):
        for topic, d in w.items():
            merged[topic].update(d)
    bad = compare_with_in_process(merged, load_params('healthy'), load_scenario(None), n)
    # the restarted recorder matches each topic's writer at its own time: a topic's gap runs
    # from the end of the crashed segment to that topic's first window in the new one

    def allowed(b):
        if not b.endswith(' missing'):
            return False
        topic, k = b.split('[')[0], int(b.split('[')[1].split(']')[0])
        firsts = seg.get(f'/{topic}')
        return k_part <= k <= (min(firsts) if firsts else n)
    wrong = [b for b in bad if not allowed(b)]
    assert not wrong, '\n'.join(wrong[:20])
    print(f'recorder killed after flushing {k_flushed} windows (realtime x{rate:g}): first '
          f'segment holds windows 0-{k_part - 1}, new segment {first}-{n - 1} '
          f'(gap of {first - k_part} windows = the restart)')


def test_a_window_the_recorder_missed_is_asked_for_and_recorded(procs, tmp_path):
    """A lossy link drops the first copy of blood gases window 8 on its way to the recorder
    (as a reader misses a restarted producer's re-sent window it matched late): the recorder
    asks the process for it, as a block asks for its input, and the bag is complete."""
    bag, n, drop = tmp_path / 'gap.mcap', 20, 8
    relay = procs.start(os.path.join(os.path.dirname(__file__), 'lossy_relay.py'), 'gap',
                        str(drop), name='relay')
    recorder = procs.start('-m', 'copd_twin.nodes.recorder_node', '--ros-args',
                           '-r', '__ns:=/gap', '-r', '/clock:=/gap/clock',
                           '-r', 'blood_gases:=lossy/blood_gases', '-p', f'path:={bag}',
                           name='recorder')
    twin = procs.start('-m', 'copd_twin.launch', '--duration', str(n), '--mode', 'realtime',
                       '--rate', '4', '--namespace', 'gap', '--record', str(bag), '--no-viz',
                       '--nodes', 'clock,sensor,controller,actuator,process',
                       '--max-restarts', '0', name='twin')
    procs.wait_line(relay, 'ready', timeout=120)
    procs.wait_line(relay, f'dropped {drop}', timeout=120)
    procs.wait_line(relay, f'relayed {drop} again', timeout=60)
    assert procs.wait(twin, 120) == 0, twin.output
    assert procs.wait(recorder, 60) == 0, recorder.output
    windows, other = read_bag(bag)
    assert sorted(windows['/gap/lossy/blood_gases']) == list(range(n + 1))
    assert all(sorted(windows[t]) == list(range(n)) for t in windows
               if t != '/gap/lossy/blood_gases'), {t: len(d) for t, d in windows.items()}
    asked = [json.loads(m.value) for _, m in other['/gap/twin_status'] if m.key == 'recorder']
    assert any((s.get('need') or {}).get('blood_gases') == [drop, drop] for s in asked), asked[-3:]
    assert ' gap' not in recorder.output and 'incomplete' not in recorder.output


@pytest.mark.filterwarnings("ignore:RRD file has no footer")     # the crashed segment
def test_kill9_of_the_viz_restarts_it_into_the_same_recording(ros_env, tmp_path):
    """The viz node is supervised like the recorder: the twin runs on, the restarted viz
    logs into the same Rerun recording (one id per launch) and, with --rerun-save, into a new
    file segment; the crashed segment stays readable. The viz runs at nice 19: on a busy
    machine it may lag the twin by far, so the run is stopped (SIGTERM) once the restarted viz
    has saved a later part of it, not at a fixed end."""
    pytest.importorskip('rerun')
    from rerun.chunk import RrdReader
    from test_viz import read_rrd
    rrd, rrd1 = tmp_path / 'live.rrd', tmp_path / 'live.1.rrd'
    proc = subprocess.Popen([COPD_TWIN, 'launch', '--duration', '2000', '--mode', 'realtime',
                             '--rate', '4', '--rerun-save', str(rrd), '--no-viewer'],
                            env=ros_env, cwd=REPO_ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, stdin=subprocess.DEVNULL)
    path = '/process/circulation/systemic_pressure'

    def saved(f):               # (first, last) sim time of the systemic pressure saved in f
        try:
            return read_rrd(f)[0][path][1:3]
        except Exception:       # no file yet, or a chunk being written: not there yet
            return None
    try:
        wait_for_line(proc, r'running \d+ windows', 60)
        wait_until(lambda: (saved(rrd) or (0, 0))[1] > 2.0, 120, 'the viz saving 2 s')
        os.kill(node_pid(proc.pid, 'viz'), signal.SIGKILL)
        wait_for_line(proc, r'restarted viz', 60)
        seen = wait_until(lambda: (lambda r: r and r[1] > r[0] + 2.0 and r)(saved(rrd1)), 180,
                          'the restarted viz saving 2 s')
        proc.send_signal(signal.SIGTERM)
    finally:
        out = finish(proc, 120)
    assert proc.returncode == 128 + signal.SIGTERM, out
    assert killed_and_restarting('viz') in out, out
    assert f'the Rerun recording continues in {tmp_path}/live.1.rrd' in out, out
    ids = {str(r.recording_id) for f in (rrd, rrd1) for r in RrdReader(str(f)).recordings()}
    assert len(ids) == 1, ids
    before, _ = read_rrd(rrd)                        # up to the viz's last flush
    after, _ = read_rrd(rrd1)
    assert before[path][1] == pytest.approx(0.0) and before[path][2] > 2.0
    assert after[path][1] > before[path][1]          # the restarted viz logs on, later
    assert after[path][2] >= seen[1]                 # nothing it had saved was lost


def test_kill9_of_the_observer_restarts_it_and_observing_goes_on(ros_env, tmp_path):
    """`launch --observe`: the observer is supervised too; the twin runs on and the restarted
    observer keeps predicting (its PREDICTION observations are in the bag after the restart)."""
    bag = tmp_path / 'obs.mcap'
    n = 100                     # 25 s wall: room for a restart (a new process) on a busy machine
    proc = start(ros_env, '--duration', str(n), '--mode', 'realtime', '--rate', '4',
                 '--observe', '--record', str(bag))
    try:
        wait_for_line(proc, r'running \d+ windows', 60)
        wait_for_line(proc, r'\[observer\] .*first prediction', 60)
        # the process saves window k's checkpoint just after publishing it: wait for one
        ckpt = checkpoint_file(proc.pid, 'process')
        t_kill = wait_until(lambda: checkpoint_window(ckpt), 60, "the process's checkpoint")
        os.kill(node_pid(proc.pid, 'observer'), signal.SIGKILL)
        wait_for_line(proc, r'restarted observer', 60)
    finally:
        out = finish(proc, 120)
    assert proc.returncode == 0, out
    assert killed_and_restarting('observer') in out, out
    _, other = read_bag(bag)
    t_pred = sorted(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                    for _, m in other['/observer/spo2'] if m.status == m.PREDICTION)
    assert t_pred and t_pred[0] < t_kill                # before the kill
    # and after the restart, for the rest of the run: 20 s of sim at least (not to its last
    # second: on a loaded machine a realtime observer ends a few seconds behind the twin)
    assert t_pred[-1] > t_kill + 20.0, (t_kill, t_pred[-1])


# --- 5. several hosts: two network namespaces joined by a veth pair ----------------------------
def test_twin_split_across_two_hosts_equals_in_process(ros_env, tmp_path, two_hosts):
    """sensor + controller on host A, clock + actuator + process + recorder on host B."""
    from copd_twin.model.config import load_params, load_scenario
    (a, ip_a), (b, ip_b) = two_hosts
    bag = tmp_path / 'split.mcap'
    n = 20
    procs = {}
    # UDPv4 only: otherwise Fast DDS finds the other side through the shared /dev/shm;
    # LOCALHOST discovery + the other host as a static peer (no multicast needed)
    for ns, peer, nodes, extra in ((a, ip_b, 'sensor,controller', []),
                                   (b, ip_a, 'clock,actuator,process,recorder',
                                    ['--record', str(bag)])):
        env = {**ros_env, 'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4', 'ROS_STATIC_PEERS': peer}
        procs[ns] = subprocess.Popen(
            ['ip', 'netns', 'exec', ns, 'env', '-i', *[f'{k}={v}' for k, v in env.items()],
             COPD_TWIN, 'launch', '--duration', str(n), '--nodes', nodes, '--no-viz', *extra],
            cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            stdin=subprocess.DEVNULL)
    outs = {ns: finish(p, 120) for ns, p in procs.items()}
    for ns, p in procs.items():
        assert p.returncode == 0, outs[ns]
    assert f'done: {n} s sim' in outs[b]
    assert '[sensor]' in outs[a] and '[sensor]' not in outs[b]
    windows, _ = read_bag(bag)
    bad = compare_with_in_process(windows, load_params('healthy'), load_scenario(None), n)
    assert not bad, '\n'.join(bad[:20])


# --- 6. soak, short: the full 24 h is bench/bench_soak.py ---------------------------------------
def test_short_soak_no_nan_no_memory_growth_steady(venv_python, ros_env):
    code = ('import sys; sys.path.insert(0, "bench"); import bench_soak, json; '
            'r = bench_soak.soak(0.5, log=lambda s: None, period=300.0); '
            'print(json.dumps({k: r[k] for k in '
            '("ok", "nonfinite", "rss_growth", "drift", "wall")}))')
    res = run_python(venv_python, code, ros_env, 300, cwd=REPO_ROOT)
    assert res.returncode == 0, res.stderr
    r = json.loads(res.stdout.strip().splitlines()[-1])
    assert r['ok'] and r['nonfinite'] == 0 and r['rss_growth'] <= 0.05, r
    print(f"30 min sim soak (6 blocks of 5 min): {r['wall']:.1f} s wall, RSS growth "
          f"{r['rss_growth'] * 100:+.2f} %, drift {r['drift']}")


def test_sigstopped_block_in_lockstep_holds_the_clock(ros_env):
    """Lockstep: a stopped block is reported missing (clock held: lockstep waits for every
    block by construction), reported back after SIGCONT, and the run completes."""
    proc = start(ros_env, '--duration', '150', '--mode', 'lockstep')
    try:
        wait_for_line(proc, r'running \d+ windows', 60)
        wait_for_sim_time(proc, 5, 'process')
        victim = node_pid(proc.pid, 'process')
        os.kill(victim, signal.SIGSTOP)
        try:
            wait_for_line(proc, r'\[clock\] .*process missing.*the clock is held', 60)
        finally:
            os.kill(victim, signal.SIGCONT)
        wait_for_line(proc, r'\[clock\] .*process is back', 60)
    finally:
        out = finish(proc, 180)
    assert proc.returncode == 0 and 'done: 150 s sim' in out, out


RESTORE = textwrap.dedent('''
    import sys, numpy as np, rclpy
    from copd_twin.model.process import Process
    from copd_twin.nodes import checkpoint
    from copd_twin.nodes.block_node import BlockNode
    d = sys.argv[1]
    rclpy.init(args=["x", "--ros-args", "-p", f"checkpoint_dir:={d}"])
    node = BlockNode(Process)
    assert node.restored is None and node.k == 0
    state = {k: v + 1.0 for k, v in node.state_arrays.items()}
    runtime = {n: node.runtime_value(n) for n in checkpoint_runtime}
    runtime["lungs.E_T"] = 3.5                 # as if the fit node had retuned it
    out = node.block.initial_output(node.state_arrays)
    checkpoint.save(d, checkpoint.Checkpoint("process", 7, 8, node.window_ns, state, out,
                                             np.zeros((24, node.n)), runtime),
                    Process.ring_states)
    node.destroy_node()
    again = BlockNode(Process)
    assert again.k == 7 and again.restored.out_index == 8
    assert all(np.array_equal(again.state_arrays[k], v) for k, v in state.items())
    assert again.block.params.lungs.E_T == 3.5, again.block.params.lungs.E_T
    print("ok")
''').replace('checkpoint_runtime', '__import__("copd_twin.model.retune").model.retune.RUNTIME')


def test_checkpoint_restores_state_window_and_runtime_parameters(ros_env, venv_python,
                                                                  tmp_path):
    res = run_python(venv_python, RESTORE, ros_env, 120, (str(tmp_path),))
    assert res.returncode == 0 and 'ok' in res.stdout, res.stdout + res.stderr
    assert not list(tmp_path.glob('*.tmp'))     # written via tmp + os.replace


# a restarted block that never rejoins (no coordinator here) ends for a fresh start
STALLED_RESTART = textwrap.dedent('''
    import sys, time, numpy as np, rclpy
    from copd_twin.model.sensor import Sensor
    from copd_twin.nodes import checkpoint
    from copd_twin.nodes.block_node import BlockNode
    from copd_twin.nodes.protocol import run_node
    d, match_timeout = sys.argv[1], sys.argv[2]
    args = ["x", "--ros-args", "-p", f"checkpoint_dir:={d}", "-p",
            f"match_timeout:={match_timeout}", "-p", "restart_stall:=1.0"]
    rclpy.init(args=args)
    node = BlockNode(Sensor)
    out = {k: np.zeros(node.n) for k in node.block.output_names}
    checkpoint.save(d, checkpoint.Checkpoint("sensor", 5, 5, node.window_ns, node.state_arrays,
                                             out, None, {}), {})
    node.destroy_node()
    rclpy.shutdown()
    t0 = time.monotonic()
    code = run_node(lambda: BlockNode(Sensor, restarts=1), "copd-twin-sensor", argv=args)
    print("exit", code, round(time.monotonic() - t0, 1))
''')


# a coordinator that announces the run (a real node on twin_control) and nothing else
ANNOUNCER = textwrap.dedent('''
    import json, rclpy
    from diagnostic_msgs.msg import KeyValue
    from copd_twin.nodes.protocol import CONTROL_TOPIC, QOS_STATUS
    rclpy.init()
    node = rclpy.create_node("clock")
    pub = node.create_publisher(KeyValue, CONTROL_TOPIC, QOS_STATUS)
    status = KeyValue(key="clock", value=json.dumps({"state": "running", "windows": 100}))
    node.create_timer(0.2, lambda: pub.publish(status))
    print("announcing", flush=True)
    rclpy.spin(node)
''')


def stalled_restart(venv_python, env, tmp_path, match_timeout):
    return run_python(venv_python, STALLED_RESTART, env, 180, (str(tmp_path), match_timeout))


def test_a_restarted_block_that_never_rejoins_ends_for_a_fresh_start(ros_env, venv_python,
                                                                      tmp_path):
    res = stalled_restart(venv_python, ros_env, tmp_path, '0.0')
    assert res.stdout.split()[:2] == ['exit', '1'], res.stdout + res.stderr
    assert "still without the coordinator's run status: ending, for a fresh start" in \
        res.stderr, res.stderr


def test_a_restarted_block_that_gets_the_run_but_no_input_ends_for_a_fresh_start(
        ros_env, venv_python, tmp_path):
    """The run status arrives (the announcer), the input of window 5 never does: ended
    ``match_timeout`` + ``restart_stall`` after resuming (both measured from its start if the
    status never came: 20 s is only there for a slow discovery of the announcer)."""
    announcer = subprocess.Popen([venv_python, '-c', ANNOUNCER], env=ros_env, cwd=REPO_ROOT,
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                 stdin=subprocess.DEVNULL)
    try:
        wait_for_line(announcer, 'announcing', 60)
        res = stalled_restart(venv_python, ros_env, tmp_path, f'{scaled(20):g}')
    finally:
        announcer.kill()
        announcer.wait()
    assert res.stdout.split()[:2] == ['exit', '1'], res.stdout + res.stderr
    assert re.search(r'still without the input of window 5 \(\d+ s after resuming\): ending, '
                     r'for a fresh start', res.stderr), res.stderr


# --- a node whose run is complete exits even if its DDS teardown hangs ---------------------------
# PyDLL calls keep the GIL: a C-level hang that no Python thread (the first fix, a
# threading.Timer) can interrupt; the kernel's SIGALRM still ends the process
HUNG_HOLDING_THE_GIL = textwrap.dedent('''
    import ctypes, sys
    from copd_twin.nodes import process_exit
    process_exit.arm(int(sys.argv[1]), timeout=1.0)
    ctypes.PyDLL(None).sleep(60)
''')
HUNG_IN_THE_EXIT = textwrap.dedent('''
    import atexit, ctypes
    from copd_twin.nodes import process_exit
    atexit.register(ctypes.PyDLL(None).sleep, 60)    # runs in the interpreter's finalization
    process_exit.arm(0, timeout=1.0)
''')


def run_hung(venv_python, ros_env, code, *args):
    return run_python(venv_python, code, ros_env, 60, args, cwd=REPO_ROOT)


def test_a_teardown_hung_holding_the_gil_ends_by_its_deadline_as_a_complete_run(venv_python,
                                                                                ros_env):
    from copd_twin.nodes import process_exit
    res = run_hung(venv_python, ros_env, HUNG_HOLDING_THE_GIL, '0')
    assert res.returncode == -process_exit.TEARDOWN_SIGNAL, (res.returncode, res.stderr)
    assert process_exit.exit_status(res.returncode) == 0
    # the stacks, printed before the end: where the teardown hung
    assert 'Timeout (' in res.stderr and 'File "<string>", line 5' in res.stderr, res.stderr


def test_a_teardown_hung_after_a_failed_run_still_fails(venv_python, ros_env):
    from copd_twin.nodes import process_exit
    res = run_hung(venv_python, ros_env, HUNG_HOLDING_THE_GIL, '4')
    assert res.returncode == 1, (res.returncode, res.stderr)
    assert process_exit.exit_status(res.returncode) == 1


def test_a_teardown_hung_in_the_interpreters_exit_ends_by_its_deadline(venv_python, ros_env):
    from copd_twin.nodes import process_exit
    res = run_hung(venv_python, ros_env, HUNG_IN_THE_EXIT)
    assert process_exit.exit_status(res.returncode) == 0 and res.returncode != 0, res.stderr


def test_the_launcher_counts_an_end_by_the_teardown_deadline_as_a_complete_run(capsys):
    import sys
    import threading
    from copd_twin import launch
    from copd_twin.nodes import process_exit
    ends = f'import os; os.kill(os.getpid(), {int(process_exit.TEARDOWN_SIGNAL)})'
    child = launch.Child('process', 'process', [sys.executable, '-c', ends], threading.Lock())
    child.proc.wait(timeout=scaled(30))
    assert child.proc.returncode == -process_exit.TEARDOWN_SIGNAL
    assert child.poll() == 0 and child.poll() == 0
    assert capsys.readouterr().err.count('process: teardown overran after a complete run') == 1


def test_supervised_nodes_talk_udp_with_a_short_lease_unless_the_user_chose(tmp_path, capsys):
    """A restarted node must not meet its dead predecessor's proxies at its peers
    (copd_twin.nodes.dds): the launcher's nodes use UDP over loopback and a 5 s lease, and a
    restart waits for that lease; the user's own choices in the environment are kept."""
    import sys
    import threading
    from copd_twin import launch
    from copd_twin.nodes import dds, kinds
    env = dds.supervised_env({'PATH': '/bin'}, tmp_path)
    assert env[dds.TRANSPORTS_ENV] == 'UDPv4' and env['PATH'] == '/bin'
    profile = Path(env[dds.PROFILES_ENV]).read_text()
    assert '<leaseDuration><sec>5</sec><nanosec>0</nanosec></leaseDuration>' in profile
    assert 'is_default_profile="true"' in profile
    assert launch.restart_delay(0) == dds.LEASE + kinds.BACKOFF
    mine = {dds.TRANSPORTS_ENV: 'SHM', dds.PROFILES_ENV: '/etc/my_profile.xml'}
    assert dds.supervised_env(mine, tmp_path) == mine
    shows = (f'import os; print(os.environ.get({dds.TRANSPORTS_ENV!r}), '
             f'os.environ.get({dds.PROFILES_ENV!r}))')
    child = launch.Child('sensor', 'sensor', [sys.executable, '-c', shows], threading.Lock(),
                         env=env)
    child.proc.wait(timeout=scaled(30))
    child.reader.join(scaled(10))
    assert capsys.readouterr().out.split() == ['[sensor]', 'UDPv4', env[dds.PROFILES_ENV]]


def test_a_fleets_transports_default_to_udp_and_name_fast_dds_values():
    from copd_twin import fleet
    assert fleet.discovery_env({'range': 'localhost'}, 'f.yaml') == {
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}        # then nodes.dds: UDPv4
    for name, value in (('udp', 'UDPv4'), ('default', 'DEFAULT'), ('shm', 'SHM')):
        env = fleet.discovery_env({'transports': name}, 'f.yaml')
        assert env == {'FASTDDS_BUILTIN_TRANSPORTS': value}, (name, env)
    with pytest.raises(fleet.FleetError, match="discovery.transports 'tcp' is not one of"):
        fleet.discovery_env({'transports': 'tcp'}, 'f.yaml')


# a peer with the supervised profile, killed -9: how long until another participant drops it
LEASE_WATCH = textwrap.dedent('''
    import os, signal, subprocess, sys, time, rclpy
    rclpy.init()
    node = rclpy.create_node("watch")
    peer = subprocess.Popen([sys.executable, "-c", "import rclpy; from std_msgs.msg import "
                             "Empty; rclpy.init(); n = rclpy.create_node('peer'); "
                             "n.create_publisher(Empty, 'lease_probe', 1); rclpy.spin(n)"])
    while node.count_publishers("lease_probe") == 0:
        rclpy.spin_once(node, timeout_sec=0.1)
    os.kill(peer.pid, signal.SIGKILL)
    peer.wait()
    t0 = time.monotonic()
    while node.count_publishers("lease_probe") > 0 and time.monotonic() - t0 < 60:
        rclpy.spin_once(node, timeout_sec=0.1)
    print("dropped after", round(time.monotonic() - t0, 2))
''')


def test_the_supervised_profile_takes_effect_a_dead_peer_is_dropped_after_its_lease(
        venv_python, ros_env, tmp_path):
    """The generated Fast DDS profile is accepted by this Fast DDS: a peer killed -9 is
    dropped after about the 5 s lease (Fast DDS's default would keep it 20 s)."""
    from copd_twin.nodes import dds
    res = run_python(venv_python, LEASE_WATCH, dds.supervised_env(ros_env, tmp_path), 120)
    assert res.returncode == 0, res.stderr
    dropped = float(res.stdout.split()[-1])
    assert dds.LEASE - 1.5 <= dropped < 15.0, (dropped, res.stderr)
