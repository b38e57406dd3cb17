# controller -> actuator: phrenic drive and heart rate.
WindowInfo window
float64[] r_p            # 1, phrenic ramp output R_p (S.35-S.36), held over each step
float64[] heart_rate     # beats/min, heart-rate demand H (S.39)
