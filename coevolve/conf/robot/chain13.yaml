# 13 identical elements (paper §5, Table 1)
name: chain13
change_rate: 0.5
angle_range: 2.356194490192345
limit_range: 3.141592653589793
power: 0.9
motor_coefs: [100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0]
floor_penalty: 0.1
energy_coef: 0.002
