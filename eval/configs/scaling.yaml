# Scaling study: `python eval/scaling.py -m` sweeps the points below (one job per point); after the
# sweep AggregateCallback writes the table and figures into the sweep directory.
#   python eval/scaling.py -m preset=small                      # fits a 2-core machine (<= 30 min)
#   python eval/scaling.py -m hydra/launcher=submitit_slurm hydra.launcher.partition=<p> hydra.launcher.timeout_min=120
#   python eval/scaling.py aggregate=multirun/scaling/<date>/<time> publish=true   # (re)aggregate a sweep
defaults:
  - _self_
  - preset: null          # small (eval/configs/preset/small.yaml)

point:                    # one sweep point (the multirun sweeps these keys)
  n_uav: 1
  n_train: 4
  side: 10                # side x side elements per UAV

threads: 1                # torch CPU threads (and OMP_NUM_THREADS of the training subprocess)

train:
  total_frames: 200000    # SAC budget per point (env-steps)
  seed: 0
  eval_every_batches: 2   # training evaluations: the curve "time to target" is read from
  checkpoint_every_batches: 0  # periodic checkpoints of the point's training (0 = final only); > 0: a
                          # cut-off sweep rerun with the same hydra.sweep.dir continues the point from its newest one
  overrides: []           # extra train/sac.py overrides

eval:
  assignment: fast        # assignment of every method's evaluation (exact: CP-SAT per slot)
  oracle_max_uav: 1       # DP oracle only up to this many UAVs (coordinate ascent is slow)
  reference_max_uav: 4    # reference planner (learned / reference, time to target) up to this many UAVs
  target_fraction: 0.9    # training time to this fraction of the best non-oracle controller
  env_batch: 64           # env-steps/s measured with this many environments
  assign_slots: 5         # assignment-time instances (slots of the paper scenario)
  assign_repeats: 2
  exact_time_limit_s: null  # exact: optional wall-clock cap per instance [s]; null = none (results then do not depend on the machine)
  exact_work_limit: null  # exact: deterministic work budget per instance (CP-SAT deterministic s); null = the solver default

aggregate: null           # a sweep directory: aggregate its point.json files and exit
publish: false            # aggregation: copy the figure to docs/figures/<publish_block>_study.png and the table into docs/results.md
publish_block: scaling    # the docs/results.md block (and figure name) of this study; presets learn / elements: their own

hydra:
  sweeper:
    params:
      point.n_uav: 1,2,4,8
      point.n_train: 4,8,16
      point.side: 10
  callbacks:
    aggregate:
      _target_: marl_irs.evaluation.scaling_report.AggregateCallback
  run:
    dir: outputs/scaling/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/scaling/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: u${point.n_uav}_m${point.n_train}_n${point.side}
  job:
    chdir: false
