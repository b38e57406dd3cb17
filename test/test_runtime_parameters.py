"""A running block node takes the RUNTIME parameters (validated at once, applied between
windows) and refuses invalid ones with a reason; other model parameters stay read-only."""

import textwrap

from conftest import run_python

SCRIPT = textwrap.dedent("""
    import rclpy
    from rclpy.parameter import Parameter
    from copd_twin.model.process import Process
    from copd_twin.nodes.block_node import BlockNode
    rclpy.init()
    node = BlockNode(Process)
    ok = node.set_parameters([Parameter("circulation.R_pa", Parameter.Type.DOUBLE, 0.30)])[0]
    bad = node.set_parameters([Parameter("circulation.R_pa", Parameter.Type.DOUBLE, -1.0)])[0]
    fixed = node.set_parameters([Parameter("circulation.R_s", Parameter.Type.DOUBLE, 2.0)])[0]
    print("ok", ok.successful, node.retune_pending)
    print("bad", bad.successful, bad.reason)
    print("fixed", fixed.successful, fixed.reason)
    node.apply_retune()
    print("applied", node.block.params.circulation.R_pa, node.retune_pending)
    node.destroy_node()
    rclpy.try_shutdown()
""")


def test_block_node_runtime_parameters(venv_python, ros_env):
    r = run_python(venv_python, SCRIPT, env=ros_env, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    out = r.stdout
    lines = dict(line.split(" ", 1) for line in out.splitlines() if " " in line)
    assert lines["ok"].startswith("True") and "0.3" in lines["ok"]
    assert lines["bad"].startswith("False") and "circulation.R_pa" in lines["bad"]
    assert lines["fixed"].startswith("False") and "read-only" in lines["fixed"]
    assert lines["applied"].startswith("0.3 {}")
