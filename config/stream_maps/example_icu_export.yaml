# Example mapping of a CSV export onto the twin's measurement signals (copd_twin.streams):
#   copd-twin replay export.csv --map config/stream_maps/example_icu_export.yaml --namespace p1
# for a file like
#   Time,SpO2 (%),Pulse,etCO2 (kPa),awRR,FiO2 (%),PaO2 (kPa),PaCO2 (kPa),HCO3,pH,mPAP,Comment
#   2024-03-01T08:00:00,94,88,5.9,18,28,9.1,6.2,29,7.36,24,start
# Signals, canonical units and accepted declared units: copd_twin/measures/catalogue.py.
time:
  column: Time
  unit: datetime            # ISO 8601; s | ms | min | h for a numeric time column
delimiter: ","
zero_means_missing: true    # the export writes 0 for "not measured"
columns:
  "SpO2 (%)": {signal: spo2, unit: "%"}
  Pulse: {signal: pulse_rate, unit: bpm}
  "etCO2 (kPa)": {signal: etco2, unit: kPa}
  awRR: {signal: respiratory_rate, unit: /min}
  "FiO2 (%)": {signal: fio2, unit: "%"}
  "PaO2 (kPa)": {signal: pao2, unit: kPa}
  "PaCO2 (kPa)": {signal: paco2, unit: kPa}
  HCO3: {signal: hco3, unit: mmol/L}
  pH: {signal: ph, unit: "1"}
  mPAP: {signal: p_pa_mean, unit: mmHg}
ignore: [Comment]
