# @package _global_
# A tiny run for tests and smoke checks (seconds): few envs, short episodes, small networks.
env:
  num_envs: 4
  horizon: 8
network:
  hidden: 32
optim:
  batch_size: 32
  updates_per_frame: 0.125
collector:
  total_frames: 128
  init_random_frames: 32
buffer:
  capacity: 1000
eval:
  every_batches: 2
  random_scenarios: 1
  oracle: false
  figure: true
checkpoint:
  every_batches: 1
