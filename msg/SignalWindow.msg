# Any block's monitoring outputs for one window, as named series.
# data is row-major: data[j * window.n_samples + i] is sample i of series names[j].
WindowInfo window
string block             # process | sensor | controller | actuator
string[] names           # series names (copd_twin.model.signals)
string[] units           # one unit per series
float64[] data
