# Multi-agent SAC on the UAV-IRS environment: `python train/sac.py [overrides]`.
# Validated into marl_irs.training.config.TrainConfig (unknown keys and bad values fail fast).
defaults:
  # every scenario key at its default first (configs/env/paper.yaml = marl_irs.config.EnvConfig()),
  # so that --cfg job and the run's config.yaml show the whole scenario whichever env is chosen
  - env/paper@env
  - env: paper            # scenario group: paper | random | multi | realistic (configs/env/)
  - logger: wandb         # wandb (offline) | csv | tensorboard | none (configs/logger/)
  - _self_
  - preset: null          # optional budget preset applied last: quick (tests) (configs/preset/)

env:
  backend: batched        # batched: IRSUAVBatchedEnv (fast) | pettingzoo: PettingZooWrapper(IRSUAVParallelEnv)
  num_envs: 64            # parallel environments (pettingzoo: serial copies)

seed: 0                   # one seed fixes env sampling, exploration, initialisation and updates
threads: 1                # torch CPU threads (0 = torch default); 1 is fastest for these small nets on 2 cores
device: cpu               # batched env, networks, replay buffer and updates: cpu | cuda | cuda:N | auto (cuda if
                          # available); evaluation, the pettingzoo backend and CP-SAT stay on the CPU
resume: null              # run directory (or checkpoint) to continue exactly where it stopped, in
                          # its own directory. Repeat the run's overrides: any other change that
                          # alters the run (seed, env, network, optim, buffer, eval, budgets) is
                          # refused with the list of differences; collector.total_frames (extend),
                          # logger.*, checkpoint.*, buffer.in_checkpoint and threads may change and
                          # are recorded in summary.json's "resumes". A finished run is left as it is.
resume_to_new_dir: false  # true: continue the resumed run in a new run directory instead
overwrite: false          # true: start even if the run directory holds another run's results
                          # (they are deleted first); false: such a start is refused
stop_after_batches: null  # stop after this many batches in this process (simulates a killed run)

network:
  hidden: 256             # units per hidden layer (actor and critics)
  depth: 2                # hidden layers
  activation: relu        # relu | tanh | elu
  share_params: true      # one actor / one critic shared by all UAVs (parameter sharing)
  centralised_critic: true  # each UAV's Q sees every UAV's observation and action (CTDE)
  arch: mlp               # mlp: MLPs on the flat observation (fixed U, M) | set: token encoders + mean/max pooling over
                          # trains and other UAVs, one parameter set for any U and M (needs env.observation=relative)

optim:
  lr_actor: 3.0e-4        # actor (policy) Adam learning rate
  lr_critic: 3.0e-4       # critics' Adam learning rate
  lr_alpha: 3.0e-3        # entropy-temperature Adam learning rate; the temperature adapts fast enough to keep exploring
  gamma: 0.99             # discount
  tau: 0.005              # SoftUpdate rate of the target critics
  alpha_init: 1.0         # initial entropy temperature (tuned automatically, target entropy -3 per UAV)
  reward_scale: 0.1       # env rewards x this before the loss (SAC reward scale: per-slot rewards O(1))
  batch_size: 256         # transitions per gradient step
  updates_per_frame: 0.1   # gradient steps per collected env-step (UTD): 256 per batch of 2560
  max_grad_norm: 10.0     # gradient-norm clipping (0 = off)
  action_l2: 0.0          # actor loss + this x mean squared deterministic action tanh(loc) (0 = off); with
                          # env.action_base=greedy it keeps greedy's move unless the critics prefer another
  action_l2_levels: null   # odd >= 5: the penalty pulls towards the one-step lookahead's move over this many
                          # values per axis (its residual; needs env.action_base=greedy, backend batched,
                          # action_l2 > 0; 5: 125 candidates, ~5x greedy's cost per step); null = towards 0 (greedy)

collector:
  total_frames: 200000    # env-steps in the whole run (~20k SAC updates)
  frames_per_batch: null  # null = num_envs * horizon (one episode per env per batch)
  init_random_frames: 10240  # uniformly random actions first (4 batches)

buffer:
  capacity: 300000        # transitions in the replay buffer (TensorDictReplayBuffer + LazyTensorStorage)
  in_checkpoint: true     # save the buffer with each checkpoint, for an exact resume (most of a
                          # checkpoint's size: see README "Checkpoints"); false: resume refills it

eval:
  every_batches: 10       # evaluate every N batches (0 = only at the end)
  random_scenarios: 4     # held-out random-layout scenarios besides the paper scenario
  scenario_seed: 2024     # seed of the held-out scenarios (disjoint from training seeds)
  assignment: exact       # assignment used in evaluation: exact (CP-SAT) | fast | equal | random
  rel_gap: 1.0e-3         # exact: certified relative optimality gap accepted in evaluation, in [0, 1)
  time_limit_s: null      # exact: optional wall-clock cap per slot instance [s]; null = none (default). A cap makes
                          # the evaluation depend on machine speed and load: leave it null for reported numbers
  work_limit: null        # exact: deterministic work budget per slot instance (CP-SAT deterministic s; null = the
                          # solver default); instances it leaves uncertified: eval/<set>/<controller>/uncertified_slots
  oracle: true            # DP oracle on the paper scenario (1 UAV) for the optimality gap
  figure: true            # trajectory figure at each evaluation (PNG + wandb/tensorboard image)
  reference: false        # score each layout (paper + held-out) against its own reference planner and greedy:
                          # eval/<set>/reference_fraction, eval/<set>/over_greedy; per-layout values in summary.json
  greedy_assignment: null # assignment the greedy controller (and the reference's greedy candidate) plans with: null =
                          # eval.assignment | fast (as the residual base plans; far cheaper with several UAVs). Scored
                          # with eval.assignment either way
  reference_starts: all   # starts of the several-UAV reference's best response: all (hover, SU, greedy) | greedy
                          # (greedy's only, 2-4x cheaper at 4 x 8; the others never won: docs/results_reference.md)

checkpoint:
  every_batches: 50       # periodic checkpoints (0 = final only; SIGINT/SIGTERM always save one)
  keep_last: 2            # checkpoints kept in <run>/checkpoints; older ones deleted after each save

hydra:
  run:
    # a new run: outputs/<date>/<time to the microsecond> (two runs never share one);
    # resume=<run>: that run's directory (resume_to_new_dir=true: a new one)
    dir: ${marl_irs_run_dir:${resume},${resume_to_new_dir},'outputs/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}'}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
    subdir: ${hydra.job.num}
  # Hydra's own record; a resume in place writes it to .hydra/resume-<time>, keeping the original
  output_subdir: ${marl_irs_output_subdir:${resume},${resume_to_new_dir}}
  job:
    chdir: false
  help:
    # --help: every option with its description (marl_irs.training.cli_help: the comments of
    # this file and of its groups' files) and the config groups
    template: ${marl_irs_help:}
