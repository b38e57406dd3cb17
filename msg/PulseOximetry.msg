# Pulse oximeter reading (measurement stream, topic <ns>/measured/pulse_oximetry).
# A field the device did not measure in this reading is NaN (it is counted, never used).
std_msgs/Header header   # stamp: time of the reading (sim clock); frame_id: device or source id
float64 spo2             # %, peripheral O2 saturation SpO2 (0-100, not a fraction)
float64 pulse_rate       # beats/min, pulse rate from the plethysmogram
