# A user's own modulator in place of the built-in Σ∆. From the repository root:
#
#   flatfloor run line --config examples/modulator.yaml --out out/relay
modulator:
  type: examples/my_modulator.py:RelayModulator
  params:
    on_fraction: 0.5    # open at half the thrust requested
    off_fraction: 0.2   # close below a fifth
