"""The DDS settings of the nodes that the launcher and the fleet supervise and restart.

A node killed -9 is restarted with a new DDS participant, which takes the lowest free
participant id: the dead one's, hence its locators (ports). Two failures of Fast DDS 2.14
(2.14.5 in these ROS wheels) follow; CI met one, a restarted sensor that never took its next
input:

- Its peers keep the dead participant's proxies until its lease ends (20 s by default). A
  restarted reader at the same locators can then be matched and yet receive nothing from a
  writer, for 40 s and more (``bench/bench_restart.py``, UDP only, docs/reliability.md).
- With the shared-memory transport, the restart can find the dead participant's port left
  inoperative, or remove a port segment its peers still write into: matched, and deaf
  (Fast DDS issues 5053 and 5469, pull request 4728; "does not exist when using UDP").

So the supervised nodes talk UDP over loopback (as fast here as shared memory:
docs/reliability.md), with a lease of ``LEASE`` s, and the supervisor waits that long before a restart (``launch.
restart_delay``): by then no peer holds a proxy at the new participant's locators. A user who
names the transports or a Fast DDS profile in the environment keeps them.

Standard library only: the launcher and the fleet build their children's environment with it.
"""
from pathlib import Path

TRANSPORTS_ENV = "FASTDDS_BUILTIN_TRANSPORTS"
PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
TRANSPORTS = "UDPv4"
LEASE = 5.0          # s a peer keeps the proxies of a participant it no longer hears (4
                     # announcements lost in a row on a busy machine do not drop a live one)
ANNOUNCE = 1.0       # s between a participant's announcements (its liveliness)
PROFILE_NAME = "copd_twin_supervised"


def profile_xml(lease: float = LEASE, announce: float = ANNOUNCE) -> str:
    """A Fast DDS XML profile: the default participant profile with that lease."""
    def duration(s: float) -> str:
        sec, nsec = int(s), round((s - int(s)) * 1e9)
        return f"<sec>{sec}</sec><nanosec>{nsec}</nanosec>"
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="{PROFILE_NAME}" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration>{duration(lease)}</leaseDuration>
          <leaseAnnouncement>{duration(announce)}</leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
"""


def supervised_env(environ, folder) -> dict:
    """``environ`` with what a supervised node needs that it does not set: UDP transports and
    a profile with the short lease (written into ``folder``, the run's directory)."""
    env = dict(environ)
    env.setdefault(TRANSPORTS_ENV, TRANSPORTS)
    if PROFILES_ENV not in env:
        path = Path(folder) / "fastdds_profile.xml"
        path.write_text(profile_xml())
        env[PROFILES_ENV] = str(path)
    return env
