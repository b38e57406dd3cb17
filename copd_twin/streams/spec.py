"""The devices that carry the measured signals: one message type per device, its scalar and
waveform fields and the signal of each (signals: :mod:`copd_twin.measures.catalogue`).
"""

from __future__ import annotations

from typing import NamedTuple


class Device(NamedTuple):
    """A measurement message type: its scalar and waveform fields and their signals."""
    name: str          # topic under the patient's namespace: measured/<name>
    message: str       # copd_twin_msgs message type
    scalars: tuple     # ((field, signal), ...)
    waveforms: tuple = ()   # ((field, signal), ...), sampled from stamp every sample_period

    @property
    def topic(self) -> str:
        return f"{MEASURED_PREFIX}/{self.name}"

    def fields(self) -> tuple:
        return tuple(f for f, _ in self.scalars + self.waveforms)


MEASURED_PREFIX = "measured"
DEVICES = {d.name: d for d in (
    Device("pulse_oximetry", "PulseOximetry", (("spo2", "spo2"), ("pulse_rate", "pulse_rate"))),
    Device("capnography", "Capnography",
           (("etco2", "etco2"), ("respiratory_rate", "respiratory_rate")), (("co2", "co2"),)),
    Device("spirometry", "Spirometry", (("fev1", "fev1"), ("fvc", "fvc")),
           (("flow", "flow"), ("volume", "volume"))),
    Device("blood_gas", "ArterialBloodGas",
           (("pao2", "pao2"), ("paco2", "paco2"), ("hco3", "hco3"), ("ph", "ph"))),
    Device("pulmonary_artery_pressure", "PulmonaryArteryPressure", (("mean", "p_pa_mean"),),
           (("pressure", "p_pa"),)),
    Device("heart_rate", "HeartRate", (("heart_rate", "heart_rate"),)),
    Device("inspired_o2", "InspiredOxygen", (("fio2", "fio2"),)),
    Device("inspired_co2", "InspiredCarbonDioxide", (("fico2", "fico2"),)),
)}

# signal -> (device, field) (a derived signal, fev1_fvc, has none)
SIGNAL_DEVICE = {sig: (d.name, f) for d in DEVICES.values() for f, sig in d.scalars + d.waveforms}
