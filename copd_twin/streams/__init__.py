"""Real measurement streams beside the twin: ingestion, validation, observation and alerts.

ROS-free modules (unit-testable without DDS):

- :mod:`.spec`      the devices (message types and topics) that carry the measured signals
                    (the signals themselves: :mod:`copd_twin.measures.catalogue`)
- :mod:`.readings`  one measurement (signal, time, value or waveform, source) and the running
                    derivations of a stream (e.g. mean P_pa of a catheter waveform)
- :mod:`.topics`    the topic names of the measurements, observations, alerts and drive
- :mod:`.validate`  per-sample checks with a reason for every rejection, counts per reason
- :mod:`.sources`   readers of CSV (with a mapping YAML), WFDB and rosbag2/MCAP files
- :mod:`.predict`   the twin's prediction of each measured signal from its monitor windows
- :mod:`.alerts`    clinical thresholds and stale / missing stream alerts (config/streams.yaml)
- :mod:`.observer`  validation + prediction + residuals + alerts for one patient
- :mod:`.drive`     measured inputs that replace simulated ones (FiO2, arterial gases)
- :mod:`.msgtypes`  the type store of the recordings (rosbags, from the .msg text)
- :mod:`.bagfile`   opening a rosbag2 recording, an MCAP cut short by a killed writer too
- :mod:`.sdc`       IEEE 11073 SDC metrics as readings: nomenclature codes and units, the
                    twin's clock (no network)
- :mod:`.sdc_consumer` the sdc11073 side: TLS contexts, WS-Discovery, a subscription

The ROS side lives in :mod:`copd_twin.nodes`: ``stream_codec`` (messages to and from these
modules' plain values), the nodes ``observer_node``, ``replay_node``, ``drive_node``,
``sdc_node`` and the ``copd-twin replay`` and ``copd-twin sdc`` commands (``replay_command``,
``sdc_command``).
"""
