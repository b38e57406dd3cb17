"""``copd-twin launch``: run a distributed twin, every node in its own OS process.

There is no ros2 launch with the PyPI wheels, so this is a small launcher of its own:

- starts the coordinator (``clock``), the four blocks, the recorder (``--record``) and the viz
  node (when it exists, unless ``--no-viz``) with ``python -m copd_twin.nodes.<name>_node``;
- passes parameters with ``--ros-args --params-file``: first ``config/<node>.yaml`` (the user's
  per-node defaults), then a generated file with the options of this command (later wins);
- ``--namespace NS`` puts the whole twin, its ``/clock`` included, under ``/NS``
  (``-r __ns:=/NS -r /clock:=/NS/clock``): twins side by side do not hear each other;
- prefixes every line a node prints with ``[node]``;
- supervises the nodes: a block, the recorder, the viz node or the observer that dies (any
  exit but 0 and 2, e.g. kill -9) is started again after a back-off of 0.5, 1, 2, ... s, at
  most ``--max-restarts`` times per node (then the launcher gives up); the restarted block
  continues from its checkpoint in the run directory (``<run dir>/checkpoints``, on /dev/shm
  where it has room; see :mod:`copd_twin.nodes.checkpoint`) while the coordinator holds the
  clock (lockstep) and the twin re-sends what it needs; the recorder continues in a new
  segment ``FILE.N.mcap``, the viz node in the same Rerun recording (and ``FILE.N.rrd`` with
  ``--rerun-save``) (docs/reliability.md);
- ``--drive fio2,fico2,arterial_gases`` (or a streams YAML) adds the drive node: measured
  inputs in place of simulated ones (the process reads ``drive/fio2``, ``drive/fico2``; the
  sensor ``blood_gases_driven``);
- ``--fit [FIT.yaml]`` adds the fit node (:mod:`copd_twin.nodes.fit_node`) as a participant:
  it re-estimates parameters from ``measured/*`` and pushes them to the blocks;
- ``--gateway GATEWAY.yaml`` adds the FHIR gateway node (HTTPS in, ``/NS/measured/*`` out;
  not a participant of the handshake: measurements may come at any time);
- ``--sdc='OPTIONS'`` adds the SDC consumer (``copd-twin sdc OPTIONS`` on the twin's clock and
  namespace, stopping with the run): IEEE 11073 SDC devices' metrics on measured/*;
- ``--nodes a,b`` starts only part of the twin (the rest on another host);
- stops all nodes (SIGINT, then SIGTERM, then SIGKILL) on Ctrl-C / SIGTERM, when the run ends
  or when a node dies for good, and returns non-zero when a node failed.

Exit status: 0 = complete run; 1 = a node failed (its exit status is printed); 2 = invalid
options; 130 / 143 = stopped by SIGINT / SIGTERM.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import yaml

from .nodes import dds
from .nodes.pacing import MODES, RATE_RANGE
from .nodes.process_exit import TEARDOWN_SIGNAL, exit_status

BLOCKS = ("sensor", "controller", "actuator", "process")
STOP_GRACE = 10.0          # s to wait after SIGINT before SIGTERM
KILL_GRACE = 3.0           # s to wait after SIGTERM before SIGKILL
END_GRACE = 30.0           # s the other nodes may take to exit once the coordinator finished
#                            (DDS teardown of a node can take seconds on a loaded machine)
START_TIMEOUT = 120.0      # s (wall) the coordinator waits for the participants
MAX_RESTARTS = 3           # restarts per node by default
BACKOFF = 0.5              # s before the first restart, doubled for each further one
# blocks and the coordinator resume from their checkpoints; the recorder and the viz start a
# new file segment; the observer, fit, gateway and sdc nodes start afresh (the observer's alerts
# are raised again from the next measurements)
RESTARTABLE = ("clock", *BLOCKS, "recorder", "viz", "observer", "fit", "gateway", "sdc")
NOT_PARTICIPANTS = ("clock", "sdc", "gateway")   # the coordinator does not wait for these
# exit statuses that end a node for good: 2 = invalid configuration; the coordinator's 3 (the
# participants never came up) and 4 (realtime windows never delivered) are verdicts
FINAL_EXITS = {"clock": (2, 3, 4)}
SEGMENTED = {"recorder": "path", "viz": "rerun_save"}   # node -> parameter of its output file


def restart_delay(restarts: int) -> float:
    """Seconds before a restart after ``restarts`` earlier ones: the DDS lease of the dead
    participant (no peer then holds its proxies, see :mod:`copd_twin.nodes.dds`), then
    BACKOFF, doubled each time."""
    return dds.LEASE + BACKOFF * 2 ** restarts


def segment_path(path: str, n: int) -> str:
    """File of the recorder's n-th restart: ``run.mcap`` -> ``run.1.mcap``."""
    p = Path(path)
    return str(p.with_name(f"{p.stem}.{n}{p.suffix}")) if n else str(p)


def segment_args(name: str, params: dict, restart: int, run_dir: Path) -> list:
    """Extra ROS arguments of a node's ``restart``-th start: the recorder and the viz node
    write a new file segment, never over the old one (``--params-file`` of a file written
    into ``run_dir``); [] for the other nodes."""
    key = SEGMENTED.get(name)
    if not (key and params.get(key)):
        return []
    seg = {**params, key: segment_path(params[key], restart)}
    pfile = run_dir / f"{name}.{restart}.yaml"
    pfile.write_text(yaml.safe_dump({"/**": {"ros__parameters": seg}}))
    what = "recording" if name == "recorder" else "the Rerun recording"
    print(f"copd-twin: {what} continues in {seg[key]}", flush=True)
    return ["--params-file", str(pfile)]


def add_launch_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``launch`` sub-command to an argparse ``subparsers`` of the copd-twin CLI."""
    p = subparsers.add_parser(
        "launch", help="run the distributed twin (one process per node)",
        description="Run the distributed twin: coordinator, four blocks, optional recorder, "
                    "each node in its own process.")
    p.add_argument("--preset", default="healthy", metavar="NAME|FILE",
                   help="parameter preset or model parameter YAML (default: healthy)")
    p.add_argument("--scenario", default="", metavar="FILE",
                   help="scenario name or YAML (default: rest)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="sim seconds to run (default: the scenario's duration)")
    p.add_argument("--mode", choices=MODES, default="lockstep",
                   help="lockstep: as fast as possible, deterministic; realtime: paced by "
                        "wall time x rate (default: lockstep)")
    p.add_argument("--rate", type=float, default=1.0, metavar="R",
                   help="realtime: sim seconds per wall second (default: 1)")
    p.add_argument("--window", type=float, default=None, metavar="S",
                   help="communication window (default: the preset's numerics.window)")
    p.add_argument("--namespace", default="", metavar="NS",
                   help="ROS namespace of the twin, /clock included")
    p.add_argument("--record", default=None, metavar="FILE.mcap",
                   help="record every twin topic into this rosbag2 MCAP file")
    p.add_argument("--no-viz", action="store_true",
                   help="do not start the viz node (nor the observer whose alerts it shows)")
    p.add_argument("--observe", nargs="?", const="", default=None, metavar="STREAMS.yaml",
                   help="also run the observer: predictions, residuals and alerts for the "
                        "measurement streams (thresholds: config/streams.yaml or this file)")
    p.add_argument("--drive", default=None, metavar="WHAT|STREAMS.yaml",
                   help="measured inputs in place of simulated ones, via the drive node: "
                        "'fio2' (inspired O2 from measured/inspired_o2), 'fico2' (inspired "
                        "CO2 from measured/inspired_co2), 'arterial_gases' (measured/blood_gas "
                        "into the sensor), comma-separated; or a streams YAML whose drive: "
                        "section selects them")
    p.add_argument("--fit", nargs="?", const="", default=None, metavar="FIT.yaml",
                   help="also run the fit node: re-estimates the patient's parameters from "
                        "the measurement streams and pushes them to the blocks (its "
                        "parameters, e.g. update_period, params: from this YAML mapping)")
    p.add_argument("--gateway", default=None, metavar="GATEWAY.yaml",
                   help="also run the FHIR gateway with this config (docs/devices.md)")
    p.add_argument("--sdc", default=None, metavar="'OPTIONS'",
                   help="also run the SDC consumer with these `copd-twin sdc` options, e.g. "
                        "--sdc='--epr urn:uuid:... --tls-dir certs/' (needs --mode realtime "
                        "--rate 1: a device runs on the wall clock)")
    p.add_argument("--nodes", default="", metavar="A,B,...",
                   help="start only these nodes of the twin (e.g. sensor,controller here, the "
                        "rest on another host); the coordinator still waits for all")
    p.add_argument("--max-restarts", type=int, default=MAX_RESTARTS, metavar="N",
                   help="restart a block that dies at most N times, after 0.5, 1, 2 ... s "
                        f"(0 = never; default: {MAX_RESTARTS})")
    from .viz.cli import add_viz_arguments      # --rerun-save, --rerun-connect, ... (viz)
    add_viz_arguments(p)
    p.set_defaults(func=run_launch)
    return p


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="copd-twin")
    add_launch_parser(parser.add_subparsers(dest="command", required=True))
    return parser


# --- checking the options before starting anything ------------------------------------------
class LaunchError(ValueError):
    pass


def check_options(args) -> dict:
    """Validate the options (one-line LaunchError) and return the run's settings."""
    from .model.config import apply_overrides, load_params, load_scenario
    try:
        params = load_params(args.preset)
        scenario = load_scenario(args.scenario or None)
        if args.window is not None:
            params = apply_overrides(params, {"numerics": {"window": args.window}}, "--window")
    except ValueError as e:
        raise LaunchError(str(e)) from None
    duration = scenario.duration if args.duration is None else args.duration
    if not (duration > 0 and duration < float("inf")):
        raise LaunchError(f"--duration must be positive, got {duration:g}")
    if args.max_restarts < 0:
        raise LaunchError(f"--max-restarts must be >= 0, got {args.max_restarts}")
    if not RATE_RANGE[0] <= args.rate <= RATE_RANGE[1]:
        raise LaunchError(f"--rate must be in [{RATE_RANGE[0]:g}, {RATE_RANGE[1]:g}] sim s per "
                          f"wall s, got {args.rate:g}")
    from .streams.topics import check_namespace
    try:
        namespace = check_namespace(args.namespace)
    except ValueError as e:
        raise LaunchError(str(e)) from None
    if args.record and (Path(args.record).exists() or Path(args.record + ".part").exists()):
        raise LaunchError(f"--record: {args.record} exists already")
    if args.observe:
        from .streams.alerts import load_config
        try:
            load_config(args.observe)
        except ValueError as e:
            raise LaunchError(f"--observe: {e}") from None
    if getattr(args, "gateway", None):
        from .streams.fhir_access import load_gateway_config
        try:
            load_gateway_config(args.gateway)
        except ValueError as e:
            raise LaunchError(f"--gateway: {e}") from None
    return {"duration": duration, "namespace": namespace, "window": params.numerics.window,
            "drive": drive_settings(args), "fit": fit_settings(args),
            "sdc": sdc_argv(args, namespace)}


def fit_settings(args) -> dict | None:
    """``--fit [FIT.yaml]``: the fit node's parameters (None without ``--fit``)."""
    from .model.config import read_yaml_file
    if getattr(args, "fit", None) is None:
        return None
    out = {"preset": args.preset, "targets": list(BLOCKS)}
    if args.fit:
        try:
            extra = read_yaml_file(args.fit)
        except ValueError as e:
            raise LaunchError(f"--fit: {e}") from None
        if not isinstance(extra, dict):
            raise LaunchError(f"--fit {args.fit}: expected a mapping of fit node parameters")
        out.update(extra)
    return out


def sdc_argv(args, namespace: str) -> list | None:
    """``--sdc``: the SDC consumer's command line (its options checked now), on the twin's
    clock and namespace, stopping with the run; None without --sdc."""
    if args.sdc is None:
        return None
    import shlex
    from .nodes.sdc_command import add_sdc_arguments, check_args
    if args.mode != "realtime" or args.rate != 1.0:
        raise LaunchError("--sdc needs --mode realtime --rate 1 (a device runs on the wall "
                          "clock)")
    p = argparse.ArgumentParser(prog="--sdc", add_help=False, exit_on_error=False)
    add_sdc_arguments(p)
    try:
        argv = shlex.split(args.sdc)
        opts, extra = p.parse_known_args(argv)
        if extra:
            raise ValueError(f"unknown options {' '.join(extra)}")
        if opts.namespace or opts.clock != "auto" or opts.exit_after is not None:
            raise ValueError("the launcher sets --namespace, --clock and the end")
        check_args(opts)
    except (ValueError, argparse.ArgumentError) as e:
        raise LaunchError(f"--sdc: {e}") from None
    return [*argv, "--clock", "sim", "--exit-with-twin",
            *(["--namespace", namespace] if namespace else [])]


DRIVABLE = {"fio2": "measured", "fico2": "measured", "arterial_gases": "measured"}


def drive_settings(args) -> dict | None:
    """``--drive``: {"config": streams YAML for the drive node (None: write ``yaml``),
    "yaml": its text, "fio2": bool, "fico2": bool, "arterial_gases": bool}; None without
    ``--drive``."""
    from .model.config import read_yaml_file
    from .streams.alerts import load_config
    if args.drive is None:
        return None
    spec = args.drive.strip()
    try:
        if spec.endswith((".yaml", ".yml")) or Path(spec).is_file():
            config, text = spec, None
            drive = load_config(spec)["drive"]
        else:
            what = [w.strip() for w in spec.split(",") if w.strip()]
            unknown = [w for w in what if w not in DRIVABLE]
            if unknown or not what:
                raise LaunchError(f"--drive {spec!r}: one or more of {', '.join(DRIVABLE)} "
                                  f"(comma-separated), or a streams YAML")
            base = read_yaml_file(args.observe) if args.observe else {}
            base = dict(base or {})
            base["drive"] = {**(base.get("drive") or {}), **{w: DRIVABLE[w] for w in what}}
            config, text = None, yaml.safe_dump(base)
            drive = {**load_config(args.observe or None)["drive"], **base["drive"]}
    except (OSError, yaml.YAMLError, ValueError) as e:
        raise LaunchError(f"--drive: {e}") from None
    out = {"config": config, "yaml": text,
           "fio2": drive.get("fio2") == "measured",
           "fico2": drive.get("fico2") == "measured",
           "arterial_gases": drive.get("arterial_gases") == "measured"}
    if not (out["fio2"] or out["fico2"] or out["arterial_gases"]):
        raise LaunchError(f"--drive {spec}: its drive: section drives nothing (set drive.fio2, "
                          f"drive.fico2 or drive.arterial_gases to measured)")
    return out


def node_parameters(args, settings: dict, participants: list, checkpoint_dir=None) -> dict:
    """ROS parameters of each node, from the command line options."""
    block = {"preset": args.preset, "scenario_file": args.scenario}
    if args.window is not None:
        block["numerics"] = {"window": float(args.window)}
    out = {name: dict(block) for name in BLOCKS}
    if checkpoint_dir:
        for name in BLOCKS:
            out[name]["checkpoint_dir"] = str(checkpoint_dir)
    out["clock"] = {"mode": args.mode, "rate": float(args.rate),
                    "duration": float(settings["duration"]), "scenario_file": args.scenario,
                    "participants": participants, "start_timeout": START_TIMEOUT}
    if checkpoint_dir:
        out["clock"]["checkpoint_dir"] = str(checkpoint_dir)
    if args.record:
        out["recorder"] = {"path": str(Path(args.record).resolve())}
    if "viz" in participants:           # one recording id: a restarted viz continues it
        out["viz"] = dict(block, recording_id=str(uuid.uuid4()))
    if "observer" in participants:
        out["observer"] = {"config": args.observe or "", "preset": args.preset,
                           "exit_with_twin": True}
    if settings.get("fit") is not None:
        out["fit"] = dict(settings["fit"])
    if getattr(args, "gateway", None):
        out["gateway"] = {"config": str(Path(args.gateway).resolve())}
    drive = settings["drive"]
    if drive:
        out["drive"] = {"config": drive["config"] or ""}
        out["process"]["drive_fio2"] = drive["fio2"]
        out["process"]["drive_fico2"] = drive["fico2"]
    return out


def node_remaps(settings: dict) -> dict:
    """Extra ``-r`` remappings per node: with the arterial gases driven, the sensor reads the
    drive node's ``blood_gases_driven`` instead of the process's ``blood_gases``."""
    from .streams.topics import DRIVEN_GASES_TOPIC
    drive = settings["drive"]
    if drive and drive["arterial_gases"]:
        return {"sensor": ["-r", f"blood_gases:={DRIVEN_GASES_TOPIC}"]}
    return {}


SHM_MIN_FREE = 512 * 2**20  # bytes free on /dev/shm to put the run directory there


def run_dir_base() -> str | None:
    """Where the run directory goes: /dev/shm (tmpfs) where there is one. The blocks write
    their checkpoints there every window (the process's is ~8 MB: its 120 s delay history),
    which costs far less in memory than on disk (bench/bench_distributed.py measures it). A
    checkpoint has to survive the node, not the machine."""
    shm = Path("/dev/shm")
    try:
        st = os.statvfs(shm)
    except OSError:
        return None
    roomy = st.f_bavail * st.f_frsize >= SHM_MIN_FREE      # a container's 64 MB is not
    return str(shm) if roomy and os.access(shm, os.W_OK) else None


# --- the plan: which processes, with which parameters (pure; test/test_launch_plan.py) -----------
@dataclasses.dataclass
class NodePlan:
    name: str                  # the node: clock, sensor, ..., recorder, viz, observer, drive
    label: str                 # prefix of its output lines (ns/name)
    params: dict               # its ROS parameters (written to <run dir>/<name>.yaml)
    ros_args: list             # its remappings
    argv: list | None = None   # a command's own options instead (sdc), no ROS arguments

    def param_files(self, run_dir: Path) -> list:
        """config/<name>.yaml (if any), then this node's parameters written to
        ``<run_dir>/<name>.yaml`` (later wins)."""
        pfile = run_dir / f"{self.name}.yaml"
        pfile.write_text(yaml.safe_dump({"/**": {"ros__parameters": self.params}}))
        return [f for f in (user_params_file(self.name), pfile) if f]

    def ros_arguments(self, run_dir: Path) -> list:
        """Its ROS arguments (after ``--ros-args``): remappings, then its parameter files."""
        return [*self.ros_args,
                *[a for f in self.param_files(run_dir) for a in ("--params-file", str(f))]]

    def command(self, param_files: list) -> list:
        if self.argv is not None:
            return [sys.executable, "-m", f"copd_twin.nodes.{self.name}_node", *self.argv]
        return [sys.executable, "-m", f"copd_twin.nodes.{self.name}_node", "--ros-args",
                *self.ros_args, *[a for f in param_files for a in ("--params-file", str(f))]]


@dataclasses.dataclass
class LaunchPlan:
    nodes: list                # the NodePlans started here, the coordinator first
    participants: list         # every node of the twin the coordinator waits for
    files: dict                # {path: text} to write before the nodes start


def make_plan(args, settings: dict, viz: bool, run_dir: Path) -> LaunchPlan:
    """The processes of a launch from its checked options (``settings`` of
    :func:`check_options`); ``viz``: the viz node is wanted and installed; ``run_dir`` the run
    directory (named, not touched). LaunchError for a bad ``--nodes``."""
    ns = settings["namespace"]
    names = ["clock", *BLOCKS]
    if args.record:
        names.append("recorder")
    if args.observe is not None or viz:      # the viewer's alerts are the observer's
        names.append("observer")
    if settings["drive"]:
        names.append("drive")
    if settings.get("fit") is not None:
        names.append("fit")
    if viz:
        names.append("viz")
    if settings.get("sdc"):
        names.append("sdc")
    if getattr(args, "gateway", None):
        names.append("gateway")
    participants = [n for n in names if n not in NOT_PARTICIPANTS]
    if args.nodes:
        here = [n.strip() for n in args.nodes.split(",") if n.strip()]
        unknown = [n for n in here if n not in names]
        if unknown:
            raise LaunchError(f"--nodes: {', '.join(unknown)} not in this twin "
                              f"(valid: {', '.join(names)})")
        names = [n for n in names if n in here]
    params = node_parameters(args, settings, participants,
                             run_dir / "checkpoints" if args.max_restarts else None)
    files = {}
    if settings["drive"] and settings["drive"]["yaml"] is not None:
        drive_file = run_dir / "drive-streams.yaml"
        files[drive_file] = settings["drive"]["yaml"]
        params["drive"]["config"] = str(drive_file)
    remap = ["-r", f"__ns:=/{ns}", "-r", f"/clock:=/{ns}/clock"] if ns else []
    remaps = node_remaps(settings)
    argv = {"sdc": settings.get("sdc")}
    nodes = [NodePlan(n, f"{ns}/{n}" if ns else n, params.get(n, {}),
                      [*remap, *remaps.get(n, [])], argv.get(n)) for n in names]
    return LaunchPlan(nodes, participants, files)


def user_params_file(name: str):
    """config/<name>.yaml (per-node ROS parameters), if there is one."""
    try:
        from .model.config import config_dir
        path = config_dir() / f"{name}.yaml"
    except ValueError:
        return None
    return path if path.is_file() else None


def viz_available() -> bool:
    return importlib.util.find_spec("copd_twin.nodes.viz_node") is not None


# --- running the processes --------------------------------------------------------------------
# The coordinator paces /clock in realtime mode: on a busy machine it goes first, then the
# observer (its measurement -> residual latency is a requirement); the viz node lowers its own
# priority (its parameter nice). Raising a priority needs root or CAP_SYS_NICE; where it is
# refused the node runs at the normal one. (SCHED_FIFO was tried: no gain on the 2-core VMs,
# whose stalls of a sleeping process come from below the guest's scheduler.)
NICENESS = {"clock": -10, "observer": -5}


def _die_with_parent():
    """In the child: get SIGTERM if the launcher dies (Linux), so no node is left behind."""
    try:
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _child_setup(niceness: int):
    def setup():
        _die_with_parent()
        if niceness:
            try:
                os.nice(niceness)
            except OSError:
                pass
    return setup


class ProcessHandle:
    """A supervised process (``self.proc``, started in a session of its own)."""

    def poll(self):
        return self.proc.poll()

    def signal(self, sig) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass


class Child(ProcessHandle):
    def __init__(self, name: str, label: str, cmd: list, out_lock: threading.Lock,
                 restarts: int = 0, env: dict | None = None):
        """A node's process: ``cmd`` in ``env`` (default: ours), with its restart count."""
        self.name, self.label, self.cmd, self.restarts = name, label, cmd, restarts
        self.env = os.environ if env is None else env
        self.overran = False
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            env={**self.env, "PYTHONUNBUFFERED": "1", "COPD_TWIN_RESTARTS": str(restarts)},
            start_new_session=True, preexec_fn=_child_setup(NICENESS.get(name, 0)))
        self.reader = threading.Thread(target=self._pump, args=(out_lock,), daemon=True)
        self.reader.start()

    def poll(self):
        """The node's exit status: a complete run whose teardown overran its deadline (see
        :mod:`copd_twin.nodes.process_exit`) counts as 0, once said."""
        code = self.proc.poll()
        if code == -TEARDOWN_SIGNAL and not self.overran:
            self.overran = True
            print(f"copd-twin launch: {self.label}: teardown overran after a complete run; "
                  "ended by its deadline", file=sys.stderr, flush=True)
        return exit_status(code)

    def _pump(self, lock):
        for raw in self.proc.stdout:
            line = raw.decode(errors="replace").rstrip("\n")
            with lock:
                print(f"[{self.label}] {line}", flush=True)


def stop_all(children: list) -> None:
    for sig, grace in ((signal.SIGINT, STOP_GRACE), (signal.SIGTERM, KILL_GRACE),
                       (signal.SIGKILL, KILL_GRACE)):
        alive = [c for c in children if c.poll() is None]
        if not alive:
            break
        for c in alive:
            c.signal(sig)
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline and any(c.poll() is None for c in alive):
            time.sleep(0.05)
    for c in children:
        c.reader.join(timeout=2.0)


def run_launch(args) -> int:
    """Run the twin described by the parsed ``launch`` options; return the exit status."""
    from .viz.cli import Viewer
    try:
        settings = check_options(args)
        viewer = Viewer(args)          # the viz options (127.0.0.1-only viewer server)
    except ValueError as e:
        print(f"copd-twin launch: error: {e}", file=sys.stderr)
        return 2
    ns = settings["namespace"]
    run_dir = Path(tempfile.mkdtemp(prefix="copd-twin-launch-", dir=run_dir_base()))
    try:
        plan = make_plan(args, settings, viewer.enabled and viz_available(), run_dir)
    except LaunchError as e:
        shutil.rmtree(run_dir, ignore_errors=True)
        print(f"copd-twin launch: error: {e}", file=sys.stderr)
        return 2
    for path, text in plan.files.items():
        path.write_text(text)
    names = [node.name for node in plan.nodes]
    params = {node.name: node.params for node in plan.nodes}
    lock = threading.Lock()
    children = []
    stop_signal = []
    handlers = {sig: signal.signal(sig, lambda s, f: stop_signal.append(s))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    status = 0
    try:
        print(f"copd-twin launch: {', '.join(names)}" + (f" in /{ns}" if ns else "") +
              f", {settings['duration']:g} s {args.mode}", flush=True)
        if "viz" in names:
            viewer.start()             # before the nodes; prints the viewer URL
            params["viz"].update(viewer.node_parameters())
        env = dds.supervised_env(os.environ, run_dir)
        for node in plan.nodes:
            cmd = node.command(node.param_files(run_dir))
            children.append(Child(node.name, node.label, cmd, lock, env=env))
        t_end = None
        restart_at = {}                # index in children -> monotonic time of the restart
        while not stop_signal:
            coordinator = children[0]
            now = time.monotonic()
            for i, t in list(restart_at.items()):
                if now >= t:
                    del restart_at[i]
                    old = children[i]
                    cmd = [*old.cmd, *segment_args(old.name, params[old.name],
                                                   old.restarts + 1, run_dir)]
                    children[i] = Child(old.name, old.label, cmd, lock, old.restarts + 1,
                                        old.env)
                    print(f"copd-twin launch: restarted {old.label} (restart "
                          f"{old.restarts + 1} of {args.max_restarts})", flush=True)
            failed = [(i, c) for i, c in enumerate(children)
                      if i not in restart_at and c.poll() not in (None, 0)]
            fatal = []
            for i, c in failed:
                code = c.poll()
                final = code in FINAL_EXITS.get(c.name, (2,))
                restart = (c.name in RESTARTABLE and not final and t_end is None
                           and c.restarts < args.max_restarts)
                print(f"copd-twin launch: {c.label} died (exit status {_describe(code)})" +
                      (f"; restarting in {restart_delay(c.restarts):g} s" if restart else
                       "; giving up" if c.name in RESTARTABLE and not final else ""),
                      file=sys.stderr, flush=True)
                if restart:
                    c.reader.join(timeout=2.0)
                    restart_at[i] = now + restart_delay(c.restarts)
                else:
                    fatal.append(c)
            if fatal:
                status = 1
                break
            if coordinator.name != "clock":       # --nodes: the coordinator is elsewhere
                if all(c.poll() == 0 for c in children):
                    break
            elif coordinator.poll() == 0:
                t_end = t_end or time.monotonic()
                if all(c.poll() == 0 for c in children):
                    break
                if time.monotonic() - t_end > END_GRACE:
                    late = [c.label for c in children if c.poll() is None]
                    print(f"copd-twin launch: {', '.join(late)} did not exit after the end",
                          file=sys.stderr, flush=True)
                    status = 1
                    break
            time.sleep(0.05)
        if stop_signal:
            status = 128 + stop_signal[0]
    finally:
        stop_all(children)
        for sig, h in handlers.items():
            signal.signal(sig, h)
        shutil.rmtree(run_dir, ignore_errors=True)
        if status == 0:
            viewer.linger()            # on a terminal: keep the live view until Ctrl-C
        viewer.stop()
    return status


def _describe(code: int) -> str:
    if code is not None and code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return str(code)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main(["launch", *sys.argv[1:]]))
