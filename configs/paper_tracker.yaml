# A tracker tuned like the paper's (Bredenbeck et al., section "Finding and Following Optimal
# Trajectories"): a time-varying LQR with soft weights, a Σ∆ modulator and a Kalman filter,
# at 10 Hz: the controller and the modulator are named here (flatfloor's defaults are its own
# tracker and the wrench Σ∆, docs/design.md §4); the observer (Kalman filter) and the valves'
# 0.1 s / 0.2 s minimum on / off times are the defaults, which are the paper's choices.
#
# Use it with the hardware plant, as the paper flew its platform:
#   flatfloor run line --config configs/paper_hardware.yaml --config configs/paper_tracker.yaml
# or alone, as the paper's simulated column (Table 2):
#   flatfloor run circle --floor flat --config configs/paper_tracker.yaml
#   flatfloor run circle --floor default --config configs/paper_tracker.yaml
# What it gives is in benchmarks/RESULTS.md, "Hardware reproduction".
controller:
  type: flatfloor.control.tvlqr:TVLQR
  rate: 10.0                # [Hz] the paper's controller and motion-capture rate
  # Q = diag(10, 10, 10, 1, 1, 1, ·), the paper's state weights:
  #   x, y [1/m²], θ [1/rad²]: 10 — soft: a 10 cm error costs as much as 0.3 N of thrust
  #   ẋ, ẏ [1/(m/s)²], θ̇ [1/(rad/s)²]: 1
  #   ω_w [1/(rad/s)²]: 1e-6. The paper leaves it out ("·"); the Riccati equation needs a
  #   positive weight, and this one is worth nothing (a 1000 rad/s error costs 1): the
  #   controller does not manage the wheel's momentum, so the wheel runs into its limit, as
  #   the paper's did on the platform.
  q: [10.0, 10.0, 10.0, 1.0, 1.0, 1.0, 1.0e-6]
  # R: the paper's R = I, for the wheel torque [1/(N m)²] as it is. For the eight thrusters
  # [1/N²] its equivalent in flatfloor's pipeline is 5.5:
  #   × 4 because the paper's tracker has no allocation. Its Σ∆ drops the negative half of
  #     each counter-facing pair's request (the LQR asks +F/4 of one thruster and −F/4 of its
  #     partner for a push F of the pair), so a requested force reaches the platform halved;
  #     flatfloor's allocation delivers all of it. Halving the force is R × 4 (the gain goes
  #     as 1/√R): a position stiffness of 3.1 N/m instead of 6.2 N/m.
  #   × 1.4 calibrated against the paper's own figures. The paper's hardware runs ask for a
  #     soft loop: fewer than 1–2 firings per second (≈ 1–2 N of thrust on average) while
  #     30–45 cm off the plan, i.e. ≲ 3 N/m; and the simulated floor-map circle must stay
  #     within 2× of the paper's 7.59 cm (14.7 cm here: the default map is steeper around the
  #     circle than the paper's DEM, and softer gains give more). 5.5 meets both with a few
  #     per cent to spare (6 puts the circle at 2.00×): a position stiffness of 2.7 N/m.
  # See benchmarks/RESULTS.md, "Hardware reproduction", for the runs behind both factors.
  r: [1.0, 5.5, 5.5, 5.5, 5.5, 5.5, 5.5, 5.5, 5.5]

# the paper's Σ∆ modulator: per thruster, a valve opens when half a pulse is owed
modulator:
  type: sigma_delta
