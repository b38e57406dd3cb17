"""Measurements of the twin and of a patient, ROS-free: the layer between the model and its
users (fit, studies, streams, viz), so that a residual on the observer, a fitted parameter and a
number on the screen mean the same thing.

- :mod:`.catalogue`: the measured signals: names, canonical units, plausible ranges, aliases,
  unit conversion;
- :mod:`.breaths`: where breaths begin (airflow or phrenic drive rising through zero) and the
  respiratory rate from those onsets;
- :mod:`.vitals`: the twin's vital signs as a monitor reports them (SpO2, EtCO2, RR, V_E, HR,
  mean P_pa, arterial gases), batch and streaming;
- :mod:`.tpss`: the time-period steady-state statistics of a run (the paper's TPSS table);
- :mod:`.spirometry`: the forced-manoeuvre metrics (FVC, FEV1, FEV1/FVC, PEFR, TLC, RV, FRC),
  streaming, batch, and their estimators on a recording.
"""
