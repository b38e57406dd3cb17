# Inspired CO2 fraction: a gas mixer's setting, or a capnograph's inspired (baseline) reading
# (topic <ns>/measured/inspired_co2; validated values that drive the twin go on <ns>/drive/fico2
# with the same type).
std_msgs/Header header   # stamp: time from which this value holds; frame_id: source id
float64 fico2            # 1, inspired CO2 fraction F_ICO2 (0 = air, 0.05 = 5 % CO2; not %)
