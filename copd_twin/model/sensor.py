"""The sensor block: central and peripheral chemoreceptors (S.24-S.26).

Inputs (blood_gases): arterial and brain pO2, pCO2 [mmHg], HCO3- [mol/L]. Outputs
(sensed_gases): the sensed values, each the gain K_(.),s times the mean of the arterial and the
brain value, and the peripheral (arterial) pO2 / pCO2 that drive the heart rate. Memoryless.
"""

import numpy as np

from .block import Block
from .jit import kernel, window_kernel
from .signals import BLOOD_GASES, SENSED_GASES

GASES = ("p_o2_sa", "p_co2_sa", "hco3_sa", "p_o2_b", "p_co2_b", "hco3_b")   # what it senses


@kernel
def sense(p_o2_sa, p_co2_sa, hco3_sa, p_o2_b, p_co2_b, hco3_b, s):
    """The chemoreceptor law for one sample, gains ``s`` (params.Sensor): the SENSED_GASES
    fields in their order (the reference solver calls it per grid point)."""
    return (s.K_O2_s * 0.5 * (p_o2_sa + p_o2_b),
            s.K_CO2_s * 0.5 * (p_co2_sa + p_co2_b),
            s.K_HCO3_s * 0.5 * (hco3_sa + hco3_b),
            s.K_O2_s * p_o2_sa,
            s.K_CO2_s * p_co2_sa)


@window_kernel
def sense_window(p_o2_sa, p_co2_sa, hco3_sa, p_o2_b, p_co2_b, hco3_b, s, out):
    """:func:`sense` over a window: ``out`` (5 x n) receives the sensed signals."""
    for i in range(out.shape[1]):
        (out[0, i], out[1, i], out[2, i], out[3, i],
         out[4, i]) = sense(p_o2_sa[i], p_co2_sa[i], hco3_sa[i], p_o2_b[i], p_co2_b[i],
                            hco3_b[i], s)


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
        out = np.empty((len(self.output_names), self.n))
        sense_window(*(np.ascontiguousarray(u[name], dtype=float) for name in GASES),
                     self.params.sensor, out)
        return dict(zip(self.output_names, out)), np.empty((0, self.n))
