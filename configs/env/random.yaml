# The paper's case with a random layout per episode, as the paper trains: a new BS position
# (uniform in area_m), a double track (straight or a 1.5-6 km arc, random heading) and train
# schedule each episode (marl_irs.scenario.sample_scenarios). Fields not listed keep the
# defaults of configs/env/paper.yaml (marl_irs.config.EnvConfig).

layout: random            # paper | random
