"""The one rosbags type store of the project: ROS 2 Jazzy's types plus copd_twin_msgs, built
from the .msg text (pure Python, no rclpy), for writing and reading recordings.

The .msg files are looked up where the message package is installed (``share/copd_twin_msgs/msg``
in an ament prefix or the venv), then in a source checkout (``msg/``): a recorder and a reader
of the same installation use the same definitions.
"""
from __future__ import annotations

from pathlib import Path

from ..model.config import ConfigError, share_dirs

MSG_PACKAGE = "copd_twin_msgs"


def msg_dir() -> Path:
    """The folder of the copd_twin_msgs .msg files (ConfigError if there is none)."""
    candidates = [d / "msg" for d in share_dirs(MSG_PACKAGE)]
    candidates.append(Path(__file__).resolve().parents[2] / "msg")
    for d in candidates:
        if any(d.glob("*.msg")):
            return d
    raise ConfigError(f"no .msg files of {MSG_PACKAGE} found (looked in "
                      + ", ".join(str(d) for d in candidates) + ")")


def ros_type_name(stem: str) -> str:
    """``BloodGases`` -> ``copd_twin_msgs/msg/BloodGases``."""
    return f"{MSG_PACKAGE}/msg/{stem}"


def typestore():
    """A rosbags typestore of ROS 2 Jazzy plus every copd_twin_msgs type."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for f in sorted(msg_dir().glob("*.msg")):
        types.update(get_types_from_msg(f.read_text(), ros_type_name(f.stem)))
    store.register(types)
    return store
