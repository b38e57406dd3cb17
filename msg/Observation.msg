# The twin beside the patient: one measured signal, the twin's prediction of it and the
# residual (topic <ns>/observer/<signal>, e.g. <ns>/observer/spo2).
uint8 MEASURED=0          # a validated measurement compared with the prediction at its time
uint8 HELD=1              # the same, but the twin had not reached the measurement's time yet:
                          # the prediction is the latest one available (prediction_stamp tells)
uint8 PREDICTION=2        # the twin's prediction alone (once per twin window): measured is NaN
std_msgs/Header header    # stamp: time of the measurement (or of the prediction); frame_id: source
string signal             # spo2, pulse_rate, etco2, respiratory_rate, heart_rate, pao2, ...
string unit               # unit of measured, predicted and residual
uint8 status              # MEASURED, HELD or PREDICTION
float64 measured          # the validated measurement (NaN for PREDICTION)
float64 predicted         # the twin's value at prediction_stamp (NaN before the twin runs)
float64 residual          # measured - predicted
builtin_interfaces/Time prediction_stamp  # sim time of the twin sample the prediction is from
