"""Personalise the twin: estimate a patient's COPD parameters from measurements.

- :mod:`.spirometry`: airway-resistance severity alpha and the emphysema pair (E_T, V_0) from a
  forced manoeuvre (volume-time, absolute volume or flow-volume), FEV1/FVC and GOLD grade;
- :mod:`.resting`: R_pa and the controller gains (H_c, co2_span, o2_gain) from vital signs;
- :mod:`.online`: the ROS-free estimator that refits as measurements arrive (the ``fit`` node,
  :mod:`copd_twin.nodes.fit_node`, wraps it);
- :mod:`.estimation`: least squares, intervals, identifiability, profile likelihood;
- :mod:`.manoeuvre`: the twin's forced manoeuvre as a fast model of a spirometry curve;
  :mod:`.streamed`: manoeuvres cut out of a streamed spirometer waveform; :mod:`.vitals`: the
  twin's vital signs as a monitor would show them;
- :mod:`.patient_data`: the CSV formats; :mod:`.synthetic`: recordings made by the twin itself;
  :mod:`.plots`: figures of a fit; :mod:`.cli`: ``copd-twin fit``.
"""
