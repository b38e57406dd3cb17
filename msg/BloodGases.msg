# process -> sensor: arterial (after the S.23 transport delay) and brain-tissue blood gases.
WindowInfo window
float64[] p_o2_sa        # mmHg, systemic arterial O2 partial pressure
float64[] p_co2_sa       # mmHg, systemic arterial CO2 partial pressure
float64[] hco3_sa        # mol/L, systemic arterial bicarbonate
float64[] p_o2_b         # mmHg, brain O2 partial pressure
float64[] p_co2_b        # mmHg, brain CO2 partial pressure
float64[] hco3_b         # mol/L, brain bicarbonate
float64[] arterial_delay # s, lung-to-artery transport delay (S.23)
