"""The signals exchanged between the four blocks: names, units, producer and consumer.

These names are the ROS topic names, the message field names (msg/) and the Rerun entity paths;
they are defined here once. Every signal of a window is an array of ``n`` samples, sample i
belonging to step i = [t_k + i dt, t_k + (i + 1) dt).

        +--------+ blood_gases +--------+ sensed_gases +------------+
        | process|------------>| sensor |------------->| controller |
        +--------+             +--------+              +------------+
             ^                                               | drive
             |               actuation   +----------+        |
             +---------------------------| actuator |<-------+
                                         +----------+
"""

from typing import NamedTuple


class Signal(NamedTuple):
    topic: str          # ROS topic (relative to the twin's namespace)
    message: str        # copd_twin_msgs message type
    producer: str
    consumer: str
    fields: tuple       # ((field, unit, description), ...)


BLOOD_GASES = Signal("blood_gases", "BloodGases", "process", "sensor", (
    ("p_o2_sa", "mmHg", "systemic arterial pO2 after the transport delay"),
    ("p_co2_sa", "mmHg", "systemic arterial pCO2 after the transport delay"),
    ("hco3_sa", "mol/L", "systemic arterial bicarbonate"),
    ("p_o2_b", "mmHg", "brain pO2"),
    ("p_co2_b", "mmHg", "brain pCO2"),
    ("hco3_b", "mol/L", "brain bicarbonate"),
    ("arterial_delay", "s", "lung-to-artery transport delay (S.23)"),
))
SENSED_GASES = Signal("sensed_gases", "SensedGases", "sensor", "controller", (
    ("p_o2_s", "mmHg", "sensed pO2 (S.24)"),
    ("p_co2_s", "mmHg", "sensed pCO2 (S.25)"),
    ("hco3_s", "mol/L", "sensed bicarbonate (S.26)"),
    ("p_o2_sa_s", "mmHg", "peripheral (arterial) pO2 signal"),
    ("p_co2_sa_s", "mmHg", "peripheral (arterial) pCO2 signal"),
))
DRIVE = Signal("drive", "RespiratoryDrive", "controller", "actuator", (
    ("r_p", "1", "phrenic drive R_p (S.35-S.36)"),
    ("heart_rate", "1/min", "heart-rate demand H (S.39)"),
))
ACTUATION = Signal("actuation", "Actuation", "actuator", "process", (
    ("p_l", "mmHg", "pleural pressure P_L (S.38)"),
    ("dp_l_dt", "mmHg/s", "dP_L/dt (S.38)"),
    ("e_lv", "mmHg/ml", "left-ventricular elastance (S.41)"),
    ("e_rv", "mmHg/ml", "right-ventricular elastance (S.41)"),
    ("vasodilation", "1", "systemic vasodilation factor tau (S.42)"),
))

LOOP = (BLOOD_GASES, SENSED_GASES, DRIVE, ACTUATION)
MONITOR_TOPIC = "monitor"  # <block>/monitor carries SignalWindow messages


def field_names(signal: Signal) -> tuple:
    return tuple(f[0] for f in signal.fields)
