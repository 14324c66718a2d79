# Hopper: pybullet_data's mjcf/hopper.xml; the task of pybullet_envs' HopperBulletEnv (power
# 0.75, gear 200 on the three joints; alive while the torso is above 0.8 m and |pitch| < 1)
name: hopper
change_rate: 0.2  # every gene ± 20 % of its hand-designed value, as the walker's
start_lift: 0.0
power: 0.75
motor_coefs: [200.0, 200.0, 200.0]
min_height: 0.8
max_pitch: 1.0
