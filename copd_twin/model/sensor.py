"""The sensor block: central and peripheral chemoreceptors (S.24-S.26).

Inputs (blood_gases): arterial and brain pO2, pCO2 [mmHg], HCO3- [mol/L]. Outputs
(sensed_gases): the sensed values, each the gain K_(.),s times the mean of the arterial and the
brain value, and the peripheral (arterial) pO2 / pCO2 that drive the heart rate. Memoryless.
"""

import numpy as np

from .block import Block
from .signals import BLOOD_GASES, SENSED_GASES


def sense(u: dict, s) -> dict:
    """Chemoreceptor outputs from blood gases ``u`` with gains ``s`` (params.Sensor)."""
    return {
        "p_o2_s": s.K_O2_s * 0.5 * (u["p_o2_sa"] + u["p_o2_b"]),
        "p_co2_s": s.K_CO2_s * 0.5 * (u["p_co2_sa"] + u["p_co2_b"]),
        "hco3_s": s.K_HCO3_s * 0.5 * (u["hco3_sa"] + u["hco3_b"]),
        "p_o2_sa_s": s.K_O2_s * np.asarray(u["p_o2_sa"], dtype=float),
        "p_co2_sa_s": s.K_CO2_s * np.asarray(u["p_co2_sa"], dtype=float),
    }


class Sensor(Block):
    name = "sensor"
    input_signal = BLOOD_GASES
    output_signal = SENSED_GASES
    monitors = ()
    states = ()
    param_groups = ("sensor", "numerics")

    def initial_state(self) -> dict:
        return {}

    def advance(self, k: int, state: dict, u: dict):
        self.check_inputs(u)
        y = sense({name: np.asarray(u[name], dtype=float) for name in self.input_names},
                  self.params.sensor)
        return y, np.empty((0, self.n))
