"""What a bridge takes in, the twin's readers get, all of it: a replay of a 1000-value burst
(3 ms apart, at 100x) reaches a reader of ``/NS/measured/*`` whole, as the FHIR gateway's
acknowledged values do (test_gateway_ros.py). Real nodes over real DDS."""
import os
import re

LISTENER = os.path.join(os.path.dirname(__file__), "measured_listener.py")


def test_a_replayed_burst_is_delivered_whole(procs, tmp_path):
    ns = f"burst{os.getpid()}"
    csv = tmp_path / "burst.csv"
    csv.write_text("time,SpO2\n" + "".join(f"{0.003 * i:.3f},{90 + i % 10}\n"
                                           for i in range(1000)))
    listener = procs.start(LISTENER, ns, name="listener")
    replay = procs.start("-m", "copd_twin.nodes.replay_node", str(csv), "--namespace", ns,
                         "--clock", "wall", "--rate", "100", "--reader", "measured_listener",
                         "--wait", "90", name="replay")
    # the listener may take readings before it prints "ready" (its first spin): they count
    lines = procs.wait_line(listener, "ready", timeout=120)
    assert procs.wait(replay, 120) == 0, replay.output[-2000:]
    assert "published 1000 readings" in replay.output
    got = [ln for ln in lines if ln.startswith("measured pulse_oximetry")]
    while len(got) < 1000:
        got += procs.wait_line(listener, "measured pulse_oximetry", timeout=60)[-1:]
    values = [float(re.search(r'"spo2": ([0-9.]+)', ln).group(1)) for ln in got]
    assert values == [90 + i % 10 for i in range(1000)]  # every one of them, in order
