# wandb through torchrl's WandbLogger. Offline by default (no network needed): runs land in
# <run dir>/wandb/offline-run-*; upload later with `wandb sync <that dir>`.
backend: wandb
project: marl-irs
mode: offline     # offline | online | disabled
progress: true    # tqdm progress bar
