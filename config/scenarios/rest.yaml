# Healthy resting state (TPSS protocol: 700 s, statistics over the last 200 s).
name: rest
duration: 700.0
fio2: [[0.0, 0.21]]
