# Pulmonary artery catheter reading (topic <ns>/measured/pulmonary_artery_pressure).
# mean is NaN when not reported; pressure may be empty (no waveform in this reading).
std_msgs/Header header   # stamp: time of the reading, and of pressure[0]; frame_id: source id
float64 mean             # mmHg, mean pulmonary artery pressure (mPAP)
float64 sample_period    # s, spacing of the pressure samples (0 when pressure is empty)
float64[] pressure       # mmHg, P_pa waveform: pressure[i] at stamp + i * sample_period
