# Baseline: apply every localizer's result every cycle, merged by inverse-covariance
# weighting, with no gate and no rule. Compare the other policies against this one.
name: trust-all
description: apply everything (baseline, no rules)
defaults:
  strategy: passive
  use: all
  merge:
    default: {pose: inverse_covariance}
rules: []
