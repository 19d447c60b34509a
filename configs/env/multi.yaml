# A multi-agent case: 4 UAV-IRSs serve 8 trains, random layout per episode (training).
# Fields not listed keep the defaults of configs/env/paper.yaml (marl_irs.config.EnvConfig).
# Radio: table 1's except rho0, which is derived from the wavelength (free space at d0,
# -55.96 dB at lambda = 2 cm) so that rho0 and lambda are consistent: a non-paper preset
# (docs/model.md, "Consistent rho0 and lambda").

n_uav: 4                  # UAV-IRS agents, 4 x 100 = 400 elements in all
n_train: 8                # trains, alternating between the two tracks in opposite directions
layout: random            # new BS, track and schedule per episode
uav:
  start_m: null           # random layout: uniform in area_m at uniform altitudes in the band
  min_separation_m: 20.0  # UAVs closer than this are penalised
  separation: penalty     # penalty | hard | none
  separation_penalty: 1.0 # per violating pair and slot
channel:
  rho0_db: null           # derived: (lambda / (4 pi d0))^2 = -55.96 dB at 2 cm (the paper's -20 dB holds at 1.26 m only)
