# Arterial blood gas analysis (topic <ns>/measured/blood_gas).
# header.stamp is the time the sample was drawn (not when the result came back).
# A value the analyser did not report is NaN.
std_msgs/Header header   # stamp: sampling time; frame_id: analyser or source id
float64 pao2             # mmHg, arterial O2 partial pressure
float64 paco2            # mmHg, arterial CO2 partial pressure
float64 hco3             # mmol/L, arterial bicarbonate (the twin's blood_gases use mol/L)
float64 ph               # 1, arterial pH
