# Capnograph or respiratory monitor reading (topic <ns>/measured/capnography).
# Scalar fields the device did not measure are NaN; co2 may be empty (no waveform in this reading).
std_msgs/Header header   # stamp: time of the reading, and of co2[0]; frame_id: source id
float64 etco2            # mmHg, end-tidal CO2 partial pressure
float64 respiratory_rate # breaths/min (from the capnogram or any respiratory monitor)
float64 sample_period    # s, spacing of the co2 samples (0 when co2 is empty)
float64[] co2            # mmHg, CO2 waveform: co2[i] at stamp + i * sample_period
