# Named parameter sets: overrides of the healthy defaults (copd_twin/model/params.py).
# COPD values from Kurian et al. 2023, Table 2 (MODEL_SPEC §2, §12).
healthy: {}
small-airways:              # R_COPD = R (1 + alpha (6 - V_A))
  lungs: {alpha: 0.205}
emphysema:                  # higher elastance and volume offset (FRC +0.90 L, TLC +0.66 L)
  lungs: {E_T: 2.75, V_0: 1.06}
pulmonary-hypertension:     # pulmonary vascular resistance (mean P_pa 35 mmHg)
  circulation: {R_pa: 0.3698}
small-airways-emphysema:
  lungs: {alpha: 0.205, E_T: 2.75, V_0: 1.06}
small-airways-pulmonary-hypertension:
  lungs: {alpha: 0.205}
  circulation: {R_pa: 0.3698}
emphysema-pulmonary-hypertension:
  lungs: {E_T: 2.75, V_0: 1.06}
  circulation: {R_pa: 0.3698}
copd-all:
  lungs: {alpha: 0.205, E_T: 2.75, V_0: 1.06}
  circulation: {R_pa: 0.3698}
