# The paper's case with a random layout per episode, as the paper trains: a new BS position
# (uniform in area_m), a double track (straight or a 1.5-6 km arc, random heading) and train
# schedule each episode (marl_irs.scenario.sample_scenarios). Fields not listed keep the
# defaults of configs/env/paper.yaml (marl_irs.config.EnvConfig).
# Radio: table 1's, rho0 = -20 dB with lambda = 2 cm kept on purpose (the paper's pair; a
# consistent rho0 would be rho0_db: null, -56 dB: docs/model.md, "Consistent rho0 and lambda").

layout: random            # paper | random
