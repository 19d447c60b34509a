# @package _global_
# eval/scaling.py with budgets that learn, the part of the grid that fits this 2-core machine in
# about two hours of background time: 1, 2, 4 UAVs x 4, 8 trains, 10x10 elements per UAV, the
# default training budget of train/sac.py (200k env-steps, 256-unit networks). Resumable: rerun
# the same command with the same hydra.sweep.dir and finished points are kept, an interrupted
# one continues from its newest checkpoint:
#   python eval/scaling.py -m preset=learn hydra.sweep.dir=multirun/scaling/learn
train:
  total_frames: 200000
  eval_every_batches: 4
  checkpoint_every_batches: 10  # periodic checkpoints: a cut-off point continues from its newest one
eval:
  assign_slots: 3
  assign_repeats: 1
hydra:
  sweeper:
    params:
      point.n_uav: 1,2,4
      point.n_train: 4,8
      point.side: 10
publish_block: scaling_learn  # aggregate=<sweep> publish=true: the scaling_learn block of docs/results.md
