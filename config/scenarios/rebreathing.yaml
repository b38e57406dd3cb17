# A rebreathing CO2 response test (after Read's method, Australas Ann Med 1967): 2 min of quiet
# breathing in air, then the subject rebreathes from a bag that starts at 7 % CO2 in O2. The
# bag's CO2 equilibrates at once with the mixed venous level and rises as the body's CO2
# accumulates; here the inspired CO2 steps to 6 % and ramps to 9 % over 4 min, the inspired O2
# is the bag's ~90 % (hyperoxia: the response is the central one), then air again.
# Inspired fractions step as [t_start, value] or ramp as [t_start, value, ramp_s].
name: rebreathing
duration: 600.0
fio2: [[0.0, 0.21], [120.0, 0.90], [360.0, 0.21]]
fico2: [[0.0, 0.0], [120.0, 0.06], [120.5, 0.09, 239.5], [360.0, 0.0]]
