# @package _global_
# eval/paper.py in <= 5 minutes (tests, smoke checks): 2 tiny trainings (train/sac.py preset=quick,
# 8-slot episodes), 2 scenario seeds, a coarse oracle grid, fewer variants. Not published to docs/.
seeds: 2
train_overrides: [preset=quick, eval.figure=false, checkpoint.every_batches=0]
train_jobs: 2
scenario:
  seeds: 2
oracle:
  xy_step_m: 55.0
  z_step_m: 50.0         # < v_max dt = 55 m, so the DP can change altitude
pathloss:
  pairs: [[2.6, 2.8], [2.2, 2.4], [3.0, 3.2]]
assignment_time:
  bench_csv: null
  sides: [4, 10]
  slots: 2
  repeats: 1
beyond:
  phase_bits: [null, 1]
  realistic: false      # 1024 elements per UAV: minutes per oracle plan
publish: false
wandb: true
