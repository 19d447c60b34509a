# torchrl's TensorboardLogger: <run dir>/tensorboard (`tensorboard --logdir outputs`).
backend: tensorboard
project: marl-irs
mode: offline
progress: true
