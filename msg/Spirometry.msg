# Airflow / spirometry (topic <ns>/measured/spirometry).
# flow and volume, when present, are waveforms of equal length sampled from header.stamp on;
# fev1 and fvc are the results of a forced manoeuvre (NaN when this message carries none).
std_msgs/Header header   # stamp: time of flow[0] (or of the manoeuvre result); frame_id: source id
float64 sample_period    # s, spacing of the waveform samples (0 when there are none)
float64[] flow           # L/s, airflow at the mouth, positive into the lungs (inspiration)
float64[] volume         # L, volume inspired above the end-expiratory level of the breath
float64 fev1             # L, forced expiratory volume in 1 s
float64 fvc              # L, forced vital capacity
