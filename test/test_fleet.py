"""A fleet of twins (copd-twin fleet): one twin per patient, the nodes of each kind hosted in one
container process, over real DDS.

Every patient's recording must equal the in-process loop of its own parameters bit for bit,
as a solo launch's does (test_distributed.py): the fleet moves the same arrays between the
same blocks. Faults are injected at a stated point of the run (a recording holding windows),
never after a guessed time (waiting.py).
"""
import os
import re
import shutil
import signal
import subprocess
import threading
import time
import types

import pytest
import yaml

from conftest import REPO_ROOT
from recordings import flushed_windows
from twin_runs import (COPD_TWIN, LIVENESS, REALTIME_TIMING, RECOVERY, children_of,
                       compare_with_in_process, read_bag, rejected, rejections)
from waiting import finish, scaled, wait_for_line, wait_until

FLEET_TIMEOUT = 300.0


def write_fleet(path, patients, **settings):
    path.write_text(yaml.safe_dump({**settings, "patients": patients}))
    return path


def start_fleet(env, fleet, *args):
    return subprocess.Popen([COPD_TWIN, 'fleet', str(fleet), *args], env=env, cwd=REPO_ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            stdin=subprocess.DEVNULL)


def containers(fleet_pid):
    """{label: pid} of the fleet's container processes."""
    out = {}
    for pid, cmd in children_of(fleet_pid).items():
        m = re.search(r'copd_twin\.nodes\.container --label (\S+)', cmd)
        if m:
            out[m.group(1)] = pid
    return out


def check_patient(tmp_path, pid, preset, n, scenario=None, out=''):
    from copd_twin.model.config import load_params, load_scenario
    windows, other = read_bag(tmp_path / f'{pid}.mcap')
    topics = set(windows) | set(other)
    assert all(t.startswith(f'/{pid}/') for t in topics), topics
    bad = compare_with_in_process(windows, load_params(preset), load_scenario(scenario), n,
                                  ns=f'/{pid}')
    mine = [ln for ln in out.splitlines() if f'{pid}.' in ln or f'{pid}/' in ln]
    assert not bad, f'{pid}: ' + '\n'.join(bad[:20]) + '\n' + '\n'.join(mine[-40:])
    return windows, other


# --- bit-identical, in few processes, with the caseload view ---------------------------------
def test_fleet_runs_each_patient_bit_identical_in_one_process_per_node_kind(ros_env, tmp_path):
    from rerun.chunk import RrdReader
    presets = {'bed1': 'healthy', 'bed2': 'emphysema', 'bed3': 'pulmonary-hypertension'}
    n = 20
    fleet = write_fleet(tmp_path / 'fleet.yaml', [
        {'id': pid, 'preset': preset, 'record': str(tmp_path / f'{pid}.mcap'),
         'observe': True} for pid, preset in presets.items()], mode='realtime', rate=4,
        duration=n)      # realtime: the view reads best effort (a lockstep burst can overflow it)
    proc = start_fleet(ros_env, fleet, '--no-viewer', '--rerun-save', str(tmp_path / 'c.rrd'))
    try:
        wait_for_line(proc, r'\[bed3\.clock\]: all participants matched', 120)
        labels = set(containers(proc.pid))
    finally:
        out = finish(proc, FLEET_TIMEOUT)
    assert proc.returncode == 0, out
    assert '3 of 3 patients completed' in out, out
    # one process per node kind for the three patients (and one for the caseload view)
    assert labels == {'clock', 'sensor', 'controller', 'actuator', 'process', 'recorder',
                      'observer', 'caseload'}, labels
    for pid, preset in presets.items():
        _, other = check_patient(tmp_path, pid, preset, n)
        # no window rejected anywhere (a node whose container was busy starting the others'
        # nodes may have been reported 'missing' for a moment, and on a busy machine a window
        # may miss its realtime deadline: liveness and timing, not data)
        assert not rejected(other, f'/{pid}', allowed=RECOVERY | LIVENESS | REALTIME_TIMING), \
            rejections(other, f'/{pid}')[0]
    # the caseload view: every patient's key vitals and the overview table naming them
    entities, overview = set(), []
    for chunk in RrdReader(str(tmp_path / 'c.rrd')).stream():
        entities.add(chunk.entity_path)
        if chunk.entity_path == '/caseload/overview' and not chunk.is_static:
            batch = chunk.to_record_batch()
            col = next(c for c in batch.schema.names if c.endswith('Text:text')
                       or c.endswith(':text'))
            overview += [str(x) for x in batch.column(col).to_pylist()]
    for pid in presets:
        for vital in ('spo2', 'heart_rate', 'p_pa_mean'):     # (RR needs 4 breaths)
            assert f'/patients/{pid}/vitals/{vital}' in entities, sorted(entities)
    assert overview and all(f'| {pid} |' in overview[-1] for pid in presets), overview[-1:]


def test_invalid_fleet_files_are_refused_with_one_line(ros_env, tmp_path):
    cases = {
        'patients: [{preset: healthy}]': 'each patient is a mapping with an id',
        'patients: [{id: a}, {id: a}]': "patient id 'a' twice",
        'patients: [{id: a, presett: healthy}]': "unknown keys ['presett']",
        'patients: [{id: a, preset: nosuch}]': 'patients[0] (a):',
        'patients: [{id: "a b"}]': 'not a valid ROS namespace',
        'hosting: sideways\npatients: [{id: a}]': "hosting 'sideways'",
        'mode: fast\npatients: [{id: a}]': "mode 'fast'",
        '[1, 2': 'fleet.yaml',
        'gateway: nosuch.yaml\npatients: [{id: a}]': 'gateway: ',
    }
    for text, message in cases.items():
        path = tmp_path / 'fleet.yaml'
        path.write_text(text)
        res = subprocess.run([COPD_TWIN, 'fleet', str(path), '--no-viz'], env=ros_env,
                             capture_output=True, text=True, timeout=scaled(60),
                             stdin=subprocess.DEVNULL)
        assert res.returncode == 2, (text, res.stdout, res.stderr)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0], (text, res.stderr)
        assert 'Traceback' not in res.stderr


# --- a container killed: every patient resumes from its checkpoint -----------------------------
@pytest.mark.parametrize('victim', ['process', 'clock'])
def test_kill9_of_a_container_restarts_its_nodes_and_every_patient_completes(ros_env, tmp_path,
                                                                           victim):
    """kill -9 of the container of every patient's process block, or of every coordinator:
    each node is started again from its own checkpoint, every run completes, bit-identical."""
    presets = {'bed1': 'healthy', 'bed2': 'small-airways'}
    n = 1500                    # lockstep at ~40-90x: both long enough to be killed mid-run
    fleet = write_fleet(tmp_path / 'fleet.yaml', [
        {'id': pid, 'preset': preset, 'record': str(tmp_path / f'{pid}.mcap')}
        for pid, preset in presets.items()], mode='lockstep', duration=n)
    proc = start_fleet(ros_env, fleet, '--no-viz')
    try:
        for _ in presets:       # the two coordinators' lines, in whichever order
            wait_for_line(proc, r'\[bed\d\.clock\]: all participants matched', 120)
        wait_until(lambda: all(flushed_windows(tmp_path / f'{pid}.mcap.part') >= 5
                               for pid in presets), 120, 'both recordings holding 5 windows')
        os.kill(containers(proc.pid)[victim], signal.SIGKILL)
        for _ in presets:
            wait_for_line(proc, rf'restarted bed\d/{victim} \(restart 1 of 3\)', 120)
    finally:
        out = finish(proc, FLEET_TIMEOUT)
    assert proc.returncode == 0, out
    assert re.search(rf'container {victim} died \(exit status killed by SIGKILL\) with 2 nodes',
                     out), out
    for pid, preset in presets.items():
        assert f'restarted {pid}/{victim} (restart 1 of 3)' in out, out
        check_patient(tmp_path, pid, preset, n, out=out)   # read_bag refuses a window twice


# --- the watched fleet file: a patient added, one removed, while the fleet runs -----------------
def test_watched_fleet_file_starts_added_and_stops_removed_patients(ros_env, tmp_path):
    fleet = write_fleet(tmp_path / 'fleet.yaml', [
        {'id': 'bed1', 'duration': 100000}], mode='realtime', rate=1)
    proc = start_fleet(ros_env, fleet, '--watch', '--no-viz')
    try:
        wait_for_line(proc, r'\[bed1\.clock\]: all participants matched', 120)
        # bed2 comes (a short lockstep-fast run: rate 1 is the fleet's, 10 s of sim), bed1 goes
        write_fleet(fleet, [{'id': 'bed2', 'duration': 10,
                             'record': str(tmp_path / 'bed2.mcap')}], mode='realtime', rate=1)
        wait_for_line(proc, r'bed1 stopped: removed from the fleet file', 60)
        wait_for_line(proc, r'copd-twin fleet: bed2 completed', 180)
        # a file that does not load leaves the fleet as it is
        fleet.write_text('patients: [{id: x, preset: nosuch}]')
        wait_for_line(proc, r'fleet file not applied, keeping the running fleet', 60)
        proc.send_signal(signal.SIGINT)
    finally:
        out = finish(proc, FLEET_TIMEOUT)
    assert proc.returncode == 128 + signal.SIGINT, out
    check_patient(tmp_path, 'bed2', 'healthy', 10)
    assert 'Traceback' not in out, out


# --- across hosts: two fleets in two network namespaces, one caseload view ----------------------
def test_fleet_split_over_two_hosts_with_one_caseload_view(ros_env, tmp_path, two_hosts):
    """Host A runs a1 and shows the caseload of both hosts; host B runs b1 (no view). Each
    side finds the other only through its static peer (UDP: the namespaces share /dev/shm)."""
    from rerun.chunk import RrdReader
    (a, ip_a), (b, ip_b) = two_hosts
    n = 20
    procs = {}
    for ns, peer, pid, remote in ((a, ip_b, 'a1', ['b1']), (b, ip_a, 'b1', [])):
        fleet = write_fleet(tmp_path / f'{pid}.yaml',
                            [{'id': pid, 'record': str(tmp_path / f'{pid}.mcap')}],
                            mode='realtime', rate=2, duration=n,
                            discovery={'range': 'localhost', 'static_peers': [peer],
                                       'transports': 'udp'},
                            caseload={'also': remote})
        view = ['--no-viewer', '--rerun-save', str(tmp_path / 'c.rrd')] if remote else \
            ['--no-viz']
        procs[ns] = subprocess.Popen(
            ['ip', 'netns', 'exec', ns, 'env', '-i', *[f'{k}={v}' for k, v in ros_env.items()],
             COPD_TWIN, 'fleet', str(fleet), *view], cwd=REPO_ROOT, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, stdin=subprocess.DEVNULL)
    outs = {ns: finish(p, FLEET_TIMEOUT) for ns, p in procs.items()}
    for ns, p in procs.items():
        assert p.returncode == 0, outs[ns]
    check_patient(tmp_path, 'a1', 'healthy', n)
    check_patient(tmp_path, 'b1', 'healthy', n)
    entities = {c.entity_path for c in RrdReader(str(tmp_path / 'c.rrd')).stream()}
    for pid in ('a1', 'b1'):
        assert f'/patients/{pid}/vitals/spo2' in entities, sorted(entities)


# --- the supervisor's start order (no processes) ---------------------------------------------
def test_coordinators_are_held_until_every_other_node_of_the_fleet_is_up(monkeypatch):
    """A coordinator starts its run's realtime deadlines: the fleet adds it only once no node
    is still being constructed (kernels loading, an observer's spirometry), so that the first
    patients' windows are not late while the last ones start."""
    from copd_twin import fleet as fl
    spec = fl.parse_fleet({'mode': 'realtime', 'patients': [{'id': 'a'}, {'id': 'b'}]})
    f = fl.Fleet(spec)
    added = []
    monkeypatch.setattr(f, 'add', lambda node: (added.append(node.id),
                                                setattr(node, 'state', 'starting')))
    for p in spec.patients.values():
        f.start_patient(p)
    assert added and not [i for i in added if i.endswith('/clock')]
    assert {f.nodes[i].state for i in ('a/clock', 'b/clock')} == {'held'}
    for i in added[:-1]:                     # all up but one: still held
        f.on_event('sensor', {'event': 'added', 'id': i})
    f.release_clocks()
    assert not [i for i in added if i.endswith('/clock')]
    f.on_event('sensor', {'event': 'added', 'id': added[-1]})
    f.release_clocks()
    assert sorted(i for i in added if i.endswith('/clock')) == ['a/clock', 'b/clock']
    # a node that never comes up holds them at most HOLD_TIMEOUT
    f.start_patient(fl.parse_fleet({'patients': [{'id': 'c'}]}).patients['c'])
    f.hold_since -= fl.HOLD_TIMEOUT + 1
    f.release_clocks()
    assert 'c/clock' in added
    for d in [f.fleet_dir, *(info['run_dir'] for info in f.patients.values())]:
        shutil.rmtree(d, ignore_errors=True)


def test_realtime_patients_start_their_windows_spread_over_the_window(monkeypatch):
    """Each coordinator of a realtime fleet gets a start phase of its own (the n-th patient
    frac(n x golden ratio)), so the patients' window boundaries, and their loops' bursts of
    work in the containers, do not all fall at the same instant; lockstep has none."""
    from copd_twin import fleet as fl
    from copd_twin.nodes.clock_node import phase_delay
    ids = [f'p{i}' for i in range(8)]
    phases = {}
    for mode in ('realtime', 'lockstep'):
        spec = fl.parse_fleet({'mode': mode, 'patients': [{'id': i} for i in ids]})
        f = fl.Fleet(spec)
        monkeypatch.setattr(f, 'add', lambda node: setattr(node, 'state', 'starting'))
        for p in spec.patients.values():
            f.start_patient(p)
        phases[mode] = [f.nodes[f'{i}/clock'].params.get('start_phase') for i in ids]
        for d in [f.fleet_dir, *(info['run_dir'] for info in f.patients.values())]:
            shutil.rmtree(d, ignore_errors=True)
    assert phases['lockstep'] == [None] * len(ids)
    got = sorted(phases['realtime'])
    assert all(0 <= p < 1 for p in got) and len(set(got)) == len(ids)
    # spread: no two of 8 closer than a quarter of an even spacing, none of the window empty
    gaps = [b - a for a, b in zip(got, got[1:] + [got[0] + 1])]
    assert min(gaps) > 0.25 / len(ids) and max(gaps) < 2.5 / len(ids), gaps
    # the start: the next instant at that phase of the wall window, at most a window away
    for now in (0.0, 12.34, 1e5 + 0.9):
        for phase in (0.0, 0.25, 0.999):
            d = phase_delay(now, phase, 2.0)
            assert 0 <= d < 2.0 and abs(((now + d) % 2.0) - 2.0 * phase) < 1e-6


# --- the restart rule: one for every node of a fleet, the same as launch's (no processes) -------
class _Container:
    """Stands in for a container process: holds what the supervisor sent it; ``code`` is its
    exit status once it died."""

    def __init__(self, key, events, lock, env=None):
        self.key, self.hosted, self.sent, self.code = key, set(), [], None
        self.reader = threading.Thread(target=lambda: None)
        self.reader.start()

    def poll(self):
        return self.code

    def send(self, **command):
        self.sent.append(command)


def _supervised(monkeypatch, data, viewer=None):
    """A Fleet of ``data`` with its containers stood in for and its clock in the test's hand:
    (fleet, {container key: [its _Containers]}, [monotonic now])."""
    from copd_twin import fleet as fl
    now = [1000.0]
    made = {}

    def container(key, *args, **kw):
        made.setdefault(key, []).append(_Container(key, *args, **kw))
        return made[key][-1]
    monkeypatch.setattr(fl, 'ContainerProcess', container)
    monkeypatch.setattr(fl, 'time', types.SimpleNamespace(monotonic=lambda: now[0]))
    return fl.Fleet(fl.parse_fleet(data), viewer=viewer), made, now


def _adds(containers, node_id):
    return [c for box in containers for c in box.sent if c['op'] == 'add' and c['id'] == node_id]


def test_the_fleets_gateway_exiting_2_is_not_restarted_as_launch_restarts_no_exit_2(
        monkeypatch, tmp_path, capsys):
    """Exit 2 is an invalid configuration (a port taken, a certificate refused) for every node
    kind, also after a restart: the fleet used to start its gateway again after it exited 2
    once it had been restarted before."""
    from fhir_helpers import make_certs, write_config
    gw, _ = write_config(tmp_path, make_certs(tmp_path))
    f, made, now = _supervised(monkeypatch, {'patients': [], 'gateway': str(gw)})
    try:
        f.step()
        f.on_event('gateway', {'event': 'added', 'id': 'gateway'})
        made['gateway'][-1].code = -signal.SIGKILL           # its container killed
        f.step()
        now[0] += 60
        f.step()
        assert len(_adds(made['gateway'], 'gateway')) == 2    # restarted once
        f.on_event('gateway', {'event': 'exited', 'id': 'gateway', 'exit': 2})
        now[0] += 60
        f.step()
        assert len(_adds(made['gateway'], 'gateway')) == 2    # not again
        err = capsys.readouterr().err
        assert 'gateway died (exit status 2); not restarted' in err, err
    finally:
        shutil.rmtree(f.fleet_dir, ignore_errors=True)


def test_a_caseload_node_that_exits_in_a_container_that_stays_up_is_restarted(
        monkeypatch, tmp_path, capsys):
    """The caseload view is supervised like any node: it exits (1) inside its container,
    which keeps running; the fleet adds it again after the back-off, with the patients."""
    from copd_twin.cli import build_parser
    from copd_twin.viz.cli import Viewer
    args = build_parser().parse_args(['fleet', 'f.yaml', '--no-viewer', '--rerun-save',
                                      str(tmp_path / 'c.rrd')])
    f, made, now = _supervised(monkeypatch, {'patients': [{'id': 'bed1'}]}, Viewer(args))
    try:
        f.start_patient(f.spec.patients['bed1'])
        f.step()
        assert len(_adds(made['caseload'], 'caseload')) == 1
        f.on_event('caseload', {'event': 'added', 'id': 'caseload'})
        f.on_event('caseload', {'event': 'exited', 'id': 'caseload', 'exit': 1})
        now[0] += 60
        f.step()
        again = _adds(made['caseload'], 'caseload')
        assert len(again) == 2 and len(made['caseload']) == 1, again   # same container
        pfile = again[-1]['args'][again[-1]['args'].index('--params-file') + 1]
        params = yaml.safe_load(open(pfile))['/**']['ros__parameters']
        assert params['patients'] == ['bed1'], params
        assert 'caseload died (exit status 1); restarting in' in capsys.readouterr().err
    finally:
        for d in [f.fleet_dir, *(info['run_dir'] for info in f.patients.values())]:
            shutil.rmtree(d, ignore_errors=True)


def test_the_caseload_view_connects_after_the_patients_full_views(monkeypatch, tmp_path):
    """The fleet prints one viewer URL; the viewer shows the recording that connected last, so
    the caseload node is added only once the full views (view: true) are up."""
    from copd_twin.cli import build_parser
    from copd_twin.viz.cli import Viewer
    args = build_parser().parse_args(['fleet', 'f.yaml', '--no-viewer', '--rerun-save',
                                      str(tmp_path / 'c.rrd')])
    f, made, now = _supervised(monkeypatch, {'patients': [{'id': 'bed1'},
                                                          {'id': 'bed2', 'view': True}]},
                               Viewer(args))
    try:
        for p in f.spec.patients.values():
            f.start_patient(p)
        assert _adds(made['viz'], 'bed2/viz')
        f.step()
        assert 'caseload' not in made                    # bed2's view still starting
        f.on_event('viz', {'event': 'added', 'id': 'bed2/viz'})
        f.step()
        assert len(_adds(made['caseload'], 'caseload')) == 1
    finally:
        for d in [f.fleet_dir, *(info['run_dir'] for info in f.patients.values())]:
            shutil.rmtree(d, ignore_errors=True)


# --- one FHIR gateway for the caseload, supervised like the patients' nodes ----------------------
def test_one_gateway_feeds_every_patient_it_may_and_is_restarted_after_kill9(procs, tmp_path):
    """The fleet's gateway maps FHIR Patient 111 to bed1 and 222 to bed2; the hub's token may
    write only 111. Its values reach /bed1/measured/* only, 222 with that token is 403; after a
    kill -9 of the gateway's container the fleet starts it again and the values flow again."""
    import ssl

    import httpx

    from copd_twin.viz.server import free_port
    from fhir_helpers import make_certs, observation, write_config
    from test_gateway_ros import LISTENER
    certs = make_certs(tmp_path)
    port = free_port()
    gw, tokens = write_config(tmp_path, certs, port=port, patients={'111': 'bed1', '222': 'bed2'},
                              clients={'hub': ['111'], 'ward': ['111', '222']})
    fleet = write_fleet(tmp_path / 'fleet.yaml', [{'id': 'bed1'}, {'id': 'bed2'}],
                        mode='realtime', rate=1, duration=100000, gateway=str(gw))
    listeners = {ns: procs.start(LISTENER, ns, name=ns) for ns in ('bed1', 'bed2')}
    proc = procs.start('-m', 'copd_twin.cli', 'fleet', str(fleet), '--no-viz', name='fleet')
    procs.wait_line(proc, 'FHIR gateway on', timeout=180)
    for listener in listeners.values():
        procs.wait_line(listener, 'ready', timeout=120)
    ctx = ssl.create_default_context(cafile=certs['ca'])
    url = f'https://127.0.0.1:{port}/fhir/Observation'
    clients = {name: httpx.Client(verify=ctx, timeout=30,
                                  headers={'Authorization': f'Bearer {token}'})
               for name, token in tokens.items()}

    def post(client, patient, n):
        return clients[client].post(url, json=observation('59408-5', 90 + n, '%', time.time(),
                                                          patient=patient, id=f'spo2-{n}'))

    def deliver(client, patient, n):
        """As a device does: again after a 503 (no twin reads it yet) or no connection."""
        def created():
            try:
                return post(client, patient, n).status_code == 201
            except httpx.TransportError:               # the gateway not listening (yet)
                return False
        wait_until(created, 60, f'value {n} accepted', poll=0.5)
    try:
        deliver('hub', '111', 1)
        line = procs.wait_line(listeners['bed1'], 'measured pulse_oximetry', timeout=30)[-1]
        assert '91.0' in line, line
        r = post('hub', '222', 2)                      # not bound to the hub's token
        assert r.status_code == 403 and 'OperationOutcome' in r.text, r.text
        deliver('ward', '222', 3)
        line = procs.wait_line(listeners['bed2'], 'measured pulse_oximetry', timeout=30)[-1]
        assert '93.0' in line, line
        # the gateway's container killed: started again, the endpoint serves again
        os.kill(containers(proc.pid)['gateway'], signal.SIGKILL)
        procs.wait_line(proc, 'restarted gateway (restart 1 of 3)', timeout=60)
        procs.wait_line(proc, 'FHIR gateway on', timeout=120)
        deliver('hub', '111', 4)
        line = procs.wait_line(listeners['bed1'], 'measured pulse_oximetry', timeout=30)[-1]
        assert '94.0' in line, line
        assert proc.poll() is None                     # the patients ran on
    finally:
        for c in clients.values():
            c.close()
        proc.send_signal(signal.SIGINT)
        out = finish(proc, FLEET_TIMEOUT)
    assert proc.returncode == 128 + signal.SIGINT, out
    assert 'Traceback' not in out, out
