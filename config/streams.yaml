# Measurement streams beside the twin (copd_twin.streams): alert thresholds, stream checks,
# observer and drive settings. `copd-twin-observer --ros-args -p config:=FILE` (or the
# observer's `config` parameter) takes another file of this shape; keys left out keep these
# defaults. Units are those of copd_twin/measures/catalogue.py (SpO2 %, pressures mmHg, rates 1/min).

alerts:
  # name: {signal, below | above, clear_margin, for, severity, source}
  #   below/above: the limit (strict: SpO2 89.9 raises, 90.0 does not)
  #   clear_margin: the value must come back this far inside the limit to clear (hysteresis)
  #   for: seconds the condition must hold on consecutive valid samples before raising (0)
  #   severity: warn | error;  source: measured (default) | predicted (the twin's prediction)
  spo2_low:                   # hypoxaemia
    signal: spo2
    below: 90.0
    clear_margin: 1.0
    severity: error
  etco2_high:                 # hypercapnia
    signal: etco2
    above: 50.0
    clear_margin: 1.0
    severity: warn
  pulmonary_hypertension:     # mean P_pa > 20 mmHg: 2022 ESC/ERS definition
    signal: p_pa_mean
    above: 20.0
    clear_margin: 0.5
    severity: warn
  airflow_obstruction:        # FEV1/FVC < 0.70 (GOLD spirometric criterion of COPD)
    signal: fev1_fvc
    below: 0.70
    severity: warn
  # the twin's own state (its predictions, one per process window): the viewer's event log
  twin_hypoxaemia:
    signal: spo2
    below: 90.0
    clear_margin: 2.0
    source: predicted
  twin_hypercapnia:
    signal: paco2
    above: 50.0
    clear_margin: 2.0
    source: predicted
  twin_hypocapnia:
    signal: paco2
    below: 30.0
    clear_margin: 2.0
    source: predicted
  twin_tachycardia:
    signal: heart_rate
    above: 120.0
    clear_margin: 5.0
    source: predicted
  twin_bradycardia:
    signal: heart_rate
    below: 45.0
    clear_margin: 3.0
    source: predicted
  twin_tachypnoea:
    signal: respiratory_rate
    above: 30.0
    clear_margin: 2.0
    source: predicted

streams:
  expected: []                # signals that must arrive: alert missing_<signal> when none is
                              # valid within missing_after seconds of the observer's start
  missing_after: 60.0         # s of the twin's clock
  stale_after: {}             # signal -> s: override of the spec's silence before stale_<signal>
                              # (the check also adapts: at least 3 typical sample intervals)
  severity: warn              # of stale_* and missing_* alerts
  resend_every: 5.0           # s: active alerts are re-sent (state ACTIVE) this often

zero_means_missing: {}        # signal -> true/false: override of the spec (e.g. etco2: false)

observer:
  publish_predictions: true   # one PREDICTION Observation per signal and twin window
  p_pa_mean_window: 5.0       # s averaged for the predicted mean P_pa, and for the measured
                              # one from a waveform-only catheter (>= 80 % covered, 1 per s)
  predict_spirometry: true    # FEV1, FVC, FEV1/FVC predicted by the twin's own forced
                              # manoeuvre with its parameters (computed once, ~1 s at start)
  horizon: 60.0               # s of twin monitor samples kept at full rate (older: window means)
  max_wait: 0.0               # wall s a measurement may wait for the twin to reach its time
                              # before it is compared with the twin's latest sample (HELD).
                              # 0: never wait (lowest latency: in realtime mode the process's
                              # window k arrives ~0.1 s after t_k on a loaded 2-core machine);
                              # e.g. 2.0: every residual exact, a session replays identically
  diagnostics_period: 1.0     # s (wall clock) between /diagnostics publications
  apnea_after: 15.0           # s of the twin's clock without a breath onset: alert twin_apnea
                              # (0: no check)

drive:
  fio2: scenario              # scenario | measured: the process takes measured/inspired_o2
  fico2: scenario             # scenario | measured: the process takes measured/inspired_co2
  arterial_gases: simulated   # simulated | measured: the sensor gets the measured blood gas
  max_hold: 3600.0            # s a measured blood gas keeps driving the sensor after its
                              # stamp; then the simulated gases are used again (an FiO2 is a
                              # setting: it holds until the next one)
