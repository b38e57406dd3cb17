# Timing of one communication window (shared by every loop message).
# A window covers [stamp, stamp + n * sample_period) of sim time; sample i is the value
# held over step i, evaluated at its midpoint stamp + (i + 0.5) * sample_period.
builtin_interfaces/Time stamp   # sim time at the start of the window
uint64 index                    # window number, 0 at t = 0
float64 sample_period           # s (the block integration step)
uint32 n_samples                # samples per array field
