"""Real measurement streams beside the twin: ingestion, validation, observation and alerts.

ROS-free modules (unit-testable without DDS):

- :mod:`.spec`      the measured signals: canonical unit, plausible range, unit conversions and
                    heuristics; the devices (message types and topics) that carry them
- :mod:`.validate`  per-sample checks with a reason for every rejection, counts per reason
- :mod:`.sources`   readers of CSV (with a mapping YAML), WFDB and rosbag2/MCAP files
- :mod:`.predict`   the twin's prediction of each measured signal from its monitor windows
- :mod:`.alerts`    clinical thresholds and stale / missing stream alerts (config/streams.yaml)
- :mod:`.observer`  validation + prediction + residuals + alerts for one patient
- :mod:`.drive`     measured inputs that replace simulated ones (FiO2, arterial gases)
- :mod:`.replay`    the ``copd-twin replay`` command (its ROS part is imported lazily)

The ROS side (:mod:`.ros`, and the nodes ``observer_node``, ``replay_node``, ``drive_node`` in
:mod:`copd_twin.nodes`) only converts messages to and from these modules' plain values.
"""
