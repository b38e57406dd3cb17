# Inspired O2 fraction, e.g. the ventilator or blender setting (topic <ns>/measured/inspired_o2;
# validated values that drive the twin go on <ns>/drive/fio2 with the same type).
std_msgs/Header header   # stamp: time from which this setting holds; frame_id: source id
float64 fio2             # 1, inspired O2 fraction F_IO2 (0.21 = room air; a fraction, not %)
