# @package _global_
# eval/scaling.py's element-count axis: 6x6, 10x10, 20x20 elements per UAV at 1 and 4 UAVs
# (4 trains), the learning budget of preset=learn. Resumable like it:
#   python eval/scaling.py -m preset=elements hydra.sweep.dir=multirun/scaling/elements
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
      point.n_uav: 1,4
      point.n_train: 4
      point.side: 6,10,20
publish_block: scaling_elements  # aggregate=<sweep> publish=true: the scaling_elements block of docs/results.md
