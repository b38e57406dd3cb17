# The default scenario of `copd-twin launch`: quiet breathing, then 12 % O2 from 120 s.
name: demo
duration: 300.0
fio2: [[0.0, 0.21], [120.0, 0.12]]
