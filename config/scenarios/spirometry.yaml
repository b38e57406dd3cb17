# Forced vital-capacity manoeuvre (MODEL_SPEC §13) after 50 s of quiet breathing.
name: spirometry
duration: 70.0
fio2: [[0.0, 0.21]]
spirometry: {t_request: 50.0, boost: 6.0, boost_duration: 2.0, forced: -20.0, residual: -1.6}
