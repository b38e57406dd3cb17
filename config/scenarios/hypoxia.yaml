# Dripps hypoxia protocol (MODEL_SPEC §13): inspired O2 stepped every 300 s.
name: hypoxia
duration: 1800.0
fio2: [[0.0, 0.21], [300.0, 0.18], [600.0, 0.16], [900.0, 0.14], [1200.0, 0.12], [1500.0, 0.10]]
