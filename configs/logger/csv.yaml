# torchrl's CSVLogger: <run dir>/logs/<exp>/scalars/*.csv; no wandb needed.
backend: csv
project: marl-irs
mode: offline
progress: true
