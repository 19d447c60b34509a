# A "realistic" preset with Mbit/s-scale rates (the paper's table 1 gives bit/s): a sub-6 GHz
# 5G carrier, a 32 x 32 half-wavelength IRS (1.37 m square), macro-cell power and the Tang et
# al. free-space model per cell (IEEE TWC 2021), coherent combining. Sources and the resulting
# rates: docs/model.md, "Realistic preset". Fields not listed keep the paper's values.

bs_m: [550.0, 350.0, 25.0]  # BS antenna 25 m above ground (3GPP TR 38.901 UMa height)
rate_model: coherent      # element amplitudes add in phase at their train
phase_bits: null          # continuous phases; 1-2 bits cost ~3.9 / ~0.9 dB (sinc^2(pi / 2^b))
channel:
  pathloss: tang          # per-cell Gt Gr G dx dy lambda^2 A^2 F F / (64 pi^3 d1^2 d2^2)
  nx: 32                  # 32 x 32 = 1024 elements per UAV
  ny: 32
  dx_m: 0.0428            # lambda / 2 at 3.5 GHz
  dy_m: 0.0428
  wavelength_m: 0.08565   # 3.5 GHz (5G NR band n78)
  tx_power_dbm: 43.0      # 20 W, below the 46 dBm (10 MHz) macro BS of 3GPP TR 36.814 evaluations
  gain_tx_dbi: 15.0       # BS sector antenna gain (3GPP TR 36.814: 14 dBi)
  gain_rx_dbi: 5.0        # train roof antenna
  noise_power_dbm: -92.0  # -174 dBm/Hz + 10 log10(20 MHz) + 9 dB noise figure (TR 36.814 UE NF)
  bandwidth_hz: 20.0e6    # as the paper
  alpha: 0.7              # reflection amplitude A (the Tang et al. test case of the project)
  pattern_exponent: 3.0   # cos^3 element pattern (eq. 1; Tang et al.'s example pattern)
  cell_gain: aperture     # G = min(8, 4 pi dx dy / lambda^2) = pi for lambda/2 cells (-4.06 dB vs 8)
  rho0_db: null           # unused by tang; null = free space at lambda (consistent, docs/model.md)
