# sensor -> controller: chemoreceptor outputs (S.24-S.26).
WindowInfo window
float64[] p_o2_s         # mmHg, sensed O2 (mean of arterial and brain, times K_O2,s)
float64[] p_co2_s        # mmHg, sensed CO2 (mean of arterial and brain, times K_CO2,s)
float64[] hco3_s         # mol/L, sensed bicarbonate (times K_HCO3,s)
float64[] p_o2_sa_s      # mmHg, peripheral (arterial) O2 signal, drives heart rate (S.39)
float64[] p_co2_sa_s     # mmHg, peripheral (arterial) CO2 signal, drives heart rate (S.39)
