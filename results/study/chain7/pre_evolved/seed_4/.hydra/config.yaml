robot:
  name: chain7
  change_rate: 0.5
  angle_range: 2.356194490192345
  limit_range: 3.141592653589793
  start_lift: null
  power: 0.9
  motor_coefs:
  - 100.0
  - 100.0
  - 100.0
  - 100.0
  - 100.0
  - 100.0
  min_height: null
  max_pitch: null
  fall_links: []
  limit_penalty: 0.0
  floor_penalty: 0.1
  energy_coef: 0.001
  options: null
condition:
  name: pre_evolved
  source: null
  source_sweep: /work/main/results/study
  options: null
budget:
  name: study
  steps: 5000000
seed: 4
seeding: independent
evaluation:
  workers: ${coevolve_cores:}
  post_eval_episodes: 3
  final_episodes: 10
es:
  name: openai_es
  pairs: 20
  sigma: 0.02
  stepsize: 0.01
  beta1: 0.9
  beta2: 0.999
  epsilon: 1.0e-08
  weight_decay: 0.005
  decay: l2
brain:
  hidden: 50
  action_noise: 0.01
  normaliser_fraction: 0.01
body:
  squash: tanh
world:
  gravity: -9.8
  timestep: 0.0165
  substeps: 4
  solver_iterations: 5
  contact_erp: 0.9
  plane_friction: 0.8
  plane_restitution: 0.5
  max_steps: 1000
  joint_perturbation: 0.1
  target_x: 1000.0
  joint_speed_limit: 5.0
  body_speed_limit: 5.0
  speed_penalty: 500.0
  null_torque: true
  scale_termination_height: true
  energy_from: torque
  loop: compiled
run:
  checkpoint_seconds: 60.0
  variation_every: 100000
logger:
  name: none
  tracking_uri: null
  experiment: coevolve-${budget.name}
