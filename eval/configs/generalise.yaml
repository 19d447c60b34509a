# Learning that generalises (issue 14): `python eval/generalise.py`. Trains `seeds` runs of
# train/sac.py with `train_overrides` (or takes `policy=`), then scores each run on a fixed
# held-out set of random layouts and the paper layout, every layout against its own reference
# planner and the greedy controller (marl_irs.evaluation.generalise). Unknown keys fail.
defaults:
  - _self_

policy: null            # run directories of train/sac.py ('policy=[a,b]', latest); null = train `seeds` first
seeds: 3                # training seeds 0..seeds-1 when no policy is given
train_overrides: [env=random]   # overrides of each training run (the paper trains on random layouts)
train_dir: null         # where trained runs go (null = <run dir>/train_seed<k>); finished runs are reused
train_jobs: 1           # training runs at a time
threads: 1              # torch CPU threads here and in training

sizes: null             # [[n_uav, n_train], ...] to run every policy at (null = its training size);
                        # sizes other than the training one need network.arch=set env.observation=relative

heldout:
  layouts: 20           # held-out random layouts (besides the paper layout); the layout is the statistical unit
  scenario_seed: 4242   # their seed: never a training seed (train/sac.py refuses seed == eval.scenario_seed)
  assignment: exact     # evaluation assignment: exact (CP-SAT, certified within rel_gap) | fast
  rel_gap: 1.0e-3       # exact: certified relative gap
  random_schedule: null # train timings of the held-out layouts: null = the training's | uniform | mixed (half meet)
  baseline_cache: outputs/generalise/baselines  # greedy + reference rollouts kept here per (env, eval, code) and reused; null = none
  work_limit: null      # exact: deterministic work budget per slot instance (null = solver default); uncertified slots are counted
  greedy_assignment: null  # what greedy (and the reference's greedy candidate) plans with: null = assignment | fast
                        # (as the residual action base plans; ~65x cheaper at 4 x 8); scored with `assignment` either way
  reference_starts: all # several UAVs: best-response starts of the reference, all (hover, SU, greedy) | greedy (2-4x cheaper at 4 x 8)

publish: false          # also write the report into docs/<report> (its generated block; the hand-written rest stays)
report: results_generalise.md

hydra:
  run:
    dir: outputs/generalise/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
  job:
    chdir: false
