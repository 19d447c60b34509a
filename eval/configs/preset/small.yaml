# @package _global_
# eval/scaling.py on a 2-core machine in <= 30 min: 1, 2, 4 UAVs x 4, 8 trains, 10x10 elements per UAV,
# short trainings (20k env-steps, 128-unit networks); exact runs uncapped by the clock (deterministic work budget).
train:
  total_frames: 20480
  overrides: [env.num_envs=32, collector.init_random_frames=5120, buffer.capacity=50000, network.hidden=128]
eval:
  assign_slots: 3
  assign_repeats: 1
hydra:
  sweeper:
    params:
      point.n_uav: 1,2,4
      point.n_train: 4,8
      point.side: 10
