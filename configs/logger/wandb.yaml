# wandb through torchrl's WandbLogger. Offline by default (no network needed): runs land in
# <run dir>/wandb/offline-run-*; upload later with `wandb sync <that dir>` (the run logs the
# exact command at its start and end). Each run is named after its overrides (n_uav=2-seed=1),
# grouped by its configuration without the seed, tagged layout/n_uav/n_train/backend, logs one
# history row per step against `frames`, and ends with policy.pt, config.yaml and summary.json
# as a versioned `model` artifact (docs/metrics.md).
backend: wandb
project: marl-irs
mode: offline     # offline | online | disabled
progress: true    # tqdm progress bar
