# Walker2D (docs/bodies.md; docs/fidelity.md W11, W14); both feet at power coefficient 30
name: walker
change_rate: 0.2
start_lift: 0.0
power: 0.4
motor_coefs: [100.0, 100.0, 30.0, 100.0, 100.0, 30.0]
min_height: 0.8
max_pitch: 1.0
