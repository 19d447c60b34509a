# The paper's evaluation (fig. 7-10, the methods table, beyond the paper): `python eval/paper.py`.
# Every key is read by marl_irs.evaluation.paper (unknown keys fail: Hydra struct mode).
defaults:
  - _self_
  - preset: null        # quick: tiny training + short horizon, <= 5 min (tests)  (eval/configs/preset/)

policy: null            # run directory of train/sac.py, a list 'policy=[a,b]', or latest (newest run under outputs/, e.g. after `make train`); null = train `seeds` first
seeds: 5                # training seeds 0..seeds-1 when no policy is given
train_overrides: []     # extra overrides for each train/sac.py run (e.g. [collector.total_frames=300000])
train_dir: null         # where trained runs go (null = <run dir>/train_seed<k>); existing finished runs are reused
threads: 1              # torch CPU threads here and in training (0 = torch default)
train_jobs: 1           # training runs at a time

scenario:
  seeds: 5              # scenario seeds 0..n-1: 0 = the fixed paper scenario, >= 1 jittered
  jitter_train_m: 150.0 # train start offsets U(-j, j) along the track
  jitter_bs_m: 20.0     # BS offset U(-j, j) in x and y

oracle:
  xy_step_m: null       # DP grid spacing (null = v_max dt / 2 = 27.5 m)
  z_step_m: 50.0        # DP grid altitude spacing
  ri_plan: equal        # OU-RI oracle plans with: equal (expected split) | random (one draw)
  ri_draw_row: true     # also report the OU-RI oracle planned the other way
altitudes: [100.0, 200.0, 300.0]   # fig. 10 fixed-altitude baselines

pathloss:               # fig. 8: trajectories for (delta_bu, delta_ut) pairs (the first is the trained one)
  pairs: [[2.6, 2.8], [2.2, 2.4], [3.0, 3.2], [2.8, 2.6]]
  train: false          # true: train one policy per pair (seed 0, same overrides); false: fly the
                        #       paper-trained policy on the other pairs (transfer) next to their oracle

assignment_time:        # fig. 7(b); read from eval/bench_assignment.py's JSON if it exists, else measured
  bench_csv: [docs/figures/assignment_bench.csv, docs/figures/assignment_bench_quick.csv]  # eval/bench_assignment.py's CSV (first found)
  sides: [4, 6, 8, 10, 14, 20]   # nx = ny elements per side
  slots: 5
  repeats: 3

beyond:
  enabled: true
  phase_bits: [null, 3, 2, 1]   # coherent model: continuous (null) and b-bit phases
  realistic: true               # also the `realistic` env preset (configs/env/realistic.yaml) if it exists
  realistic_opts:               # 1024 elements per UAV: exact CP-SAT per slot hits its 10 s limit
    oi_assignment: fast         # OI scored with the fast solver there (exact: ~4 min per episode)
    scenarios: 1                # scenario seeds 0..n-1
    grid: {xy_step_m: 55.0}     # coarser oracle grid (plans are ~10x the paper case's cost)

readings_only: false    # true: only the readings below (no policies, no training; ~2 min on 2 cores):
                        #   python eval/paper.py readings_only=true  (publishes docs/results_paper_readings.md)
readings:               # the paper's other readings (issue 15): marl_irs.evaluation.readings_stage
  enabled: true         # also run them after the full evaluation
  tables:               # [layout, rate model] pairs: paper | squares | convoy, additive | coherent
    - [paper, coherent]   # OU-RI as random phases (coherent model only) beside random association
    - [squares, additive] # the fixed-IRS squares layout, SU-OI as three fixed IRSs there
    - [squares, coherent]
  draws: 16             # random-phase draws per slot (E min_m R_m over them)
  magnitude:            # gains of OU-OI over SU-OI / OU-SI against an SNR offset (scenario 0)
    enabled: true
    offsets_db: [0, 20, 40, 60, 80, 100, 120, 140, 160]
    layouts: [paper, convoy]
    grid: {xy_step_m: 55.0, z_step_m: 50.0}   # coarse DP grid: one plan per offset and method
  grid_check:           # the DP oracle on finer grids (paper scenario): how far it moves
    enabled: true
    grids: [[27.5, 50.0], [13.75, 25.0]]      # [xy_step_m, z_step_m]

publish: true           # copy figures to docs/figures/paper_*.png and the report to docs/results_paper.md
figures_prefix: paper_  # file-name prefix of the published figures
wandb: true             # one offline wandb run with the table and figures (skipped if wandb fails)

hydra:
  run:
    dir: outputs/paper/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/paper/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
