# A clinical or stream alert raised or cleared by the observer (topic <ns>/alerts).
# One message per transition; the currently active set is re-sent every few seconds.
uint8 CLEARED=0
uint8 RAISED=1
uint8 ACTIVE=2            # re-sent while active (so a late subscriber sees it)
uint8 WARN=1              # severity, as diagnostic_msgs/DiagnosticStatus levels
uint8 ERROR=2
std_msgs/Header header    # stamp: sim time of the sample (or check) that changed the state
string name               # rule name from config/streams.yaml, e.g. spo2_low, stale_spo2
string signal             # the signal it concerns, e.g. spo2
uint8 state               # CLEARED, RAISED or ACTIVE
uint8 severity            # WARN or ERROR
float64 value             # the value that triggered it (NaN for stale / missing streams)
float64 threshold         # the limit it was compared with (s for stale / missing)
string unit               # unit of value and threshold
string text               # one line for people, e.g. "SpO2 86.0 % < 90 %"
