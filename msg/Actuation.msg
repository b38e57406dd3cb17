# actuator -> process: respiratory muscle, heart muscle and vessel actions.
WindowInfo window
float64[] p_l            # mmHg, pleural pressure P_L (S.38)
float64[] dp_l_dt        # mmHg/s, dP_L/dt (S.38)
float64[] e_lv           # mmHg/ml, left-ventricular elastance (S.41)
float64[] e_rv           # mmHg/ml, right-ventricular elastance (S.41)
float64[] vasodilation   # 1, systemic vasodilation factor tau (S.42)
