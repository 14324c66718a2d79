# HalfCheetah (docs/bodies.md; docs/fidelity.md W12, W13); the paper's termination on head, torso,
# thigh or shin contact (the released code: thighs and shins only -> drop torso from fall_links)
name: cheetah
change_rate: 0.2
power: 0.9
motor_coefs: [120.0, 90.0, 60.0, 140.0, 60.0, 30.0]
min_height: 0.3
max_pitch: 1.0
fall_links: [torso, bthigh, bshin, fthigh, fshin]
limit_penalty: 0.1
