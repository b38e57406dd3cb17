# Heart rate, e.g. from the ECG (topic <ns>/measured/heart_rate).
std_msgs/Header header   # stamp: time of the reading; frame_id: source id
float64 heart_rate       # beats/min
