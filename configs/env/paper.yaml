# The paper's case (table 1 + DESIGN.md): 1 UAV, 4 trains, 10x10 elements at 0.01 m.
# Maps one-to-one onto marl_irs.config.EnvConfig (unknown keys and out-of-range values are
# rejected with the field's name and range). Every field is listed with its default, so this
# file equals EnvConfig(). Frame: metres, z up, ground at z = 0 (DESIGN.md §2).
# Values the paper leaves open are marked "open" (choices in docs/model.md).

n_uav: 1                  # UAV-IRS agents (paper 1)
n_train: 4                # trains M (paper 4); <= n_uav * nx * ny
dt_s: 1.0                 # slot length in s (paper 1 s)
horizon: 40               # slots per episode (open: 40 s = 4 km of train travel)
layout: paper             # paper: fixed BS, tracks and schedule below | random: new BS, track, schedule per episode
bs_m: [550.0, 350.0, 0.0] # base station (paper (550, 0, 350) in Unity (x, height, z))
area_m: [0.0, 1100.0, 0.0, 700.0]  # x_min, x_max, y_min, y_max: random BS positions, observation scale

tracks:                   # open: a straight double track along x, 10 m apart, BS x +- 3 km
  - kind: straight        # straight: start_xy_m -> end_xy_m | arc: center_xy_m, radius_m, start_deg -> end_deg
    start_xy_m: [-2450.0, 0.0]    # track 0 (y = 0), arc length 0 here
    end_xy_m: [3550.0, 0.0]       # 6 km long
  - kind: straight        # track 1, 10 m south of track 0
    start_xy_m: [-2450.0, -10.0]  # arc length 0 here
    end_xy_m: [3550.0, -10.0]     # 6 km long
  # a curved track would read:
  # - {kind: arc, center_xy_m: [550.0, -1500.0], radius_m: 1500.0, start_deg: 150.0, end_deg: 30.0}

uav:
  v_max_mps: 55.0         # speed bound C6 (paper 55 m/s); displacement per slot <= v_max * dt
  l_min_m: 50.0           # altitude band C7, lower end (open: 50 m)
  l_max_m: 350.0          # altitude band C7, upper end (open: 350 m)
  start_m: null           # [[x, y, z], ...] per UAV; null = SU position (midway BS-track, 100 m)
  min_separation_m: 20.0  # minimum UAV-UAV distance (multi-UAV)
  separation: penalty     # penalty | hard (violating moves cancelled) | none
  separation_penalty: 1.0 # reward penalty per violating pair and slot
  band_penalty: 0.1       # reward penalty per UAV and slot pushed out of the band (minrate reward)

train:
  speed_mps: 100.0        # train speed (paper 100 m/s)
  track: null             # track index per train; null = alternate tracks 0, 1
  start_s_m: null         # start arc length per train; null = default schedule (docs/model.md)
  direction: null         # +1 / -1 per train; null = +1 on even tracks, -1 on odd ones
  random_schedule: uniform # random layouts: uniform (own crossing time per train) | mixed (half the layouts: trains meet)

channel:
  nx: 10                  # elements along x per UAV (paper 10)
  ny: 10                  # elements along y per UAV (paper 10)
  dx_m: 0.01              # element spacing along x (paper 0.01 m)
  dy_m: 0.01              # element spacing along y (paper 0.01 m)
  tx_power_dbm: 10.0      # BS transmit power p (paper 10 dBm)
  noise_power_dbm: -100.0 # noise power sigma^2 (paper -100 dBm)
  bandwidth_hz: 20.0e6    # bandwidth B (paper 20 MHz)
  rho0_db: -20.0          # path gain at d0 (eq. 4, paper -20 dB); null = free space (lambda / 4 pi d0)^2 (-56 dB at 2 cm)
  d0_m: 1.0               # reference distance (paper 1 m)
  delta_bu: 2.6           # path-loss exponent BS -> UAV (paper 2.6)
  delta_ut: 2.8           # path-loss exponent UAV -> train (paper 2.8)
  alpha: 1.0              # reflection amplitude (open: 1)
  pattern_exponent: 3.0   # F = cos(theta)^q (eq. 1: q = 3)
  wavelength_m: 0.02      # carrier wavelength: LoS phases (coherent model), Tang path loss (open: 0.02 m)
  pathloss: paper         # paper (eq. 4) | tang (Tang et al., IEEE TWC 2021, free space per cell)
  gain_tx_dbi: 0.0        # BS antenna gain Gt (tang only)
  gain_rx_dbi: 0.0        # train antenna gain Gr (tang only)
  cell_gain: pattern      # tang cell gain G: pattern (2 (q + 1) = 8) | aperture (min(8, 4 pi dx dy / lambda^2))
  multiuser: multicast    # band sharing: multicast (full B each, the paper) | orthogonal (B/M, power split) | orthogonal_full_power (B/M, SNR x M)
  far_field: false        # true: all elements of a UAV at its centre (fast path, error bound in docs/model.md)
  min_dist_m: 0.001       # distances clamped below at this value (zero distance stays finite)

rate_model: additive      # additive (eq. 9, the paper) | coherent (amplitudes add in phase)
phase_bits: null          # coherent model: b-bit phase quantisation; null = continuous phases
inter_uav: incoherent     # coherent model, several UAVs: incoherent (per-UAV amplitude sums add in power; no sync between airframes) | coherent (all in phase); same for 1 UAV
assignment: fast          # exact (CP-SAT) | fast (greedy) | equal | random
assignment_rel_gap: 1.0e-4  # relative optimality gap accepted by the exact solver
assignment_time_limit_s: null  # exact: optional wall-clock cap per instance [s] (null = none); a cap makes results machine-dependent
assignment_work_limit: null  # exact: deterministic work budget per instance (CP-SAT deterministic s; null = the solver default)
phase_update_s: null      # IRS phase refresh period within a slot [s], dividing dt_s; null = phases set once per slot, rate at the slot start (the paper)
reward: minrate           # minrate (normalised min rate + penalties) | paper (eq. 15)
r0_bps: 0.0               # minimum rate R0 of C2 (open: 0)
reward_scale_bps: null    # divides the rate in the reward; null = auto (static SU UAV, marl_irs.sim.reward_scale)
reward_scale_of: paper    # auto scale of: paper (the paper layout's static SU, every episode) | layout (each episode's
                          # own static SU) | greedy (each episode's own greedy-lookahead rate: ~1 per slot at greedy)
episode_mode: trajectory  # trajectory: one step per slot, trains moving (the default) | hillclimb: Algorithm 1 as a hill-climb per slot, trains frozen at a drawn slot (needs reward: paper; docs/model.md)
hillclimb_steps: 20       # hillclimb: T_max, steps per episode (truncation), in [1, horizon] (open: 20)
observation: absolute     # absolute: area-frame positions in index order (the paper's) | relative: own frame, trains and other UAVs as tokens (set policies, network.arch=set)
action_base: none         # none: the action is the move | greedy: residual, move = greedy lookahead's g + 2 a (clipped), g appended to the observation
residual_power: 1.0       # greedy base: move = g + 2 sign(a)|a|^p, p in [1, 5] (1 linear; 3 finer corrections near greedy)
base_scores: false        # greedy base: observations also end with its 27 candidate moves' scores relative to the best (base_levels^3 of them)
base_levels: 3            # greedy base: the lookahead's values per axis, odd in [3, 9]: 3 = greedy's 27 moves; 5 = a finer base of 125 (~5x the planning per step)
