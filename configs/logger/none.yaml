# No logger: metrics only in summary.json and the checkpoints.
backend: none
project: marl-irs
mode: disabled
progress: false
