"""The what-if node beside a running twin, over real DDS (``launch --whatif``): answers equal
the in-process forecast from the same window bit for bit (the fork read from the live
checkpoints), bad requests and unknown namespaces get one line naming the field, and the early
warning raises ``forecast_spo2_low`` from a forecast before the live twin gets there."""
import json
import os
import subprocess

from conftest import REPO_ROOT
from test_streams_ros import LISTENER
from twin_runs import COPD_TWIN
from waiting import scaled

from copd_twin.model.config import load_params, load_scenario
from copd_twin.model.loop import ClosedLoop
from copd_twin.streams.alerts import RAISED, load_config
from copd_twin.whatif import fork, request
from copd_twin.whatif.answer import answer

STEP_AT = 300.0            # s: the scenario's hypoxic step, far ahead of the first forecast
SCENARIO = f"name: step\nduration: 420.0\nfio2: [[0.0, 0.21], [{STEP_AT}, 0.12]]\n"


def whatif(env, *args):
    return subprocess.run([COPD_TWIN, 'whatif', *args], env=env, cwd=REPO_ROOT,
                          capture_output=True, text=True, timeout=scaled(180),
                          stdin=subprocess.DEVNULL)


def in_process(scenario_file, t_fork, spec):
    """The answer of the in-process loop forked at t_fork (the distributed twin is bit-identical
    to it)."""
    scenario = load_scenario(str(scenario_file))
    loop = ClosedLoop(load_params('healthy'), scenario)
    k = round(t_fork / (loop.n * loop.params.numerics.dt))
    for _ in range(k):
        loop.step()
    return answer(fork.from_loop(loop), scenario, request.parse(spec),
                  load_config(None)['rules'])


def test_whatif_node_answers_exactly_and_warns_before_the_twin_gets_there(procs, ros_env,
                                                                         tmp_path):
    ns = f'wi{os.getpid()}'
    scen = tmp_path / 'step.yaml'
    scen.write_text(SCENARIO)
    out = tmp_path / 'alerts.json'
    listener = procs.start(LISTENER, ns, str(out), '400', '--until-done', name='listener')
    procs.wait_line(listener, 'ready')
    twin = procs.start('-m', 'copd_twin.launch', '--scenario', str(scen), '--mode', 'realtime',
                       '--rate', '6', '--namespace', ns, '--no-viz', '--observe',
                       '--whatif', '30', '--warn-horizon', '600', name='twin')
    procs.wait_line(twin, 'what-if ready', 120)
    procs.wait_line(twin, 'first prediction', 120)        # the twin runs: checkpoints exist

    for args, spec in ((['--horizon', '60'], {'horizon': 60}),
                       (['--fio2', '0.28', '--horizon', '60'], {'fio2': 0.28, 'horizon': 60})):
        got = whatif(ros_env, '--namespace', ns, '--json', *args)
        assert got.returncode == 0, got.stderr
        live = json.loads(got.stdout)
        assert live['t_fork'] < STEP_AT
        ref = in_process(scen, live['t_fork'], spec)
        assert live['forecast'] == json.loads(json.dumps(ref['forecast'])), args

    for args, field in ((['--fio2', '3'], 'fio2'), (['--horizon', '1e9'], 'horizon'),
                        (['--protocol', 'scuba'], 'protocol')):
        bad = whatif(ros_env, '--namespace', ns, *args)
        assert bad.returncode == 2 and field in bad.stderr, bad.stderr
        assert len(bad.stderr.strip().splitlines()) == 1 and 'Traceback' not in bad.stderr
    nobody = whatif(ros_env, '--namespace', f'nobody{os.getpid()}', '--wait', '1')
    assert nobody.returncode == 2 and 'no what-if node' in nobody.stderr, nobody.stderr
    assert len(nobody.stderr.strip().splitlines()) == 1

    assert procs.wait(twin, 300) == 0, twin.output[-3000:]
    assert procs.wait(listener, 60) == 0, listener.output[-2000:]
    alerts = json.loads(out.read_text())['alerts']
    raised = [a for a in alerts if a['state'] == RAISED]
    warned = [a for a in raised if a['name'] == 'forecast_spo2_low']
    live = [a for a in raised if a['name'] == 'twin_hypoxaemia']
    assert warned and live, [a['name'] for a in raised]
    # forecast before the step, from the state of a twin still at room air; the twin itself
    # reaches the threshold only after the step
    assert warned[0]['t'] < STEP_AT < live[0]['t']
    assert 'predicted < 90 %' in warned[0]['text']
    assert 'Traceback' not in twin.output


def test_the_whatif_node_in_a_plan_launch_and_fleet(tmp_path):
    """``launch --whatif S`` and a fleet patient's ``whatif: S``: the node, not a participant,
    with the blocks' checkpoints and the early-warning interval; refused without checkpoints."""
    import pytest
    from copd_twin.supervisor.plan import make_plan
    from copd_twin.supervisor.spec import LaunchError, TwinSpec
    for spec in (TwinSpec(whatif=300.0, namespace='bed1', observe='config/streams_copd.yaml'),
                 TwinSpec.from_entry({'id': 'bed1', 'whatif': 300,
                                      'observe': 'config/streams_copd.yaml'}, {})):
        plan = make_plan(spec.check(), viz=False, run_dir=tmp_path)
        node = next(n for n in plan.nodes if n.name == 'whatif')
        assert 'whatif' not in plan.participants
        assert node.params['warn_every'] == 300.0
        assert node.params['checkpoint_dir'] == str(tmp_path / 'checkpoints')
        assert node.params['config'] == 'config/streams_copd.yaml'
    with pytest.raises(LaunchError, match='--whatif'):
        TwinSpec(whatif=10.0, max_restarts=0).check()
    with pytest.raises(LaunchError, match='--whatif'):
        TwinSpec(whatif=-1.0).check()
