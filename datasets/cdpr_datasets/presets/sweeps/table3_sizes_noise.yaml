# Table III (final pose error of the paper's task after 364.8 s of holding) over the paper's
# four robot sizes and three levels of the paper's noise (0.5x, 1x, 2x every amplitude:
# 5 cm / 2 deg / 0.2 deg / 1 % at 1x), 10 seeds each: 120 runs of 4000 control periods.
#   cdpr sweep datasets/cdpr_datasets/presets/sweeps/table3_sizes_noise.yaml --out OUT --jobs 2
# Add `estimator: [none, smoother]` under parameters for the GTSAM smoother side by side.
description: Table III over the paper's four sizes and three noise levels (paper's law, raw pose)
design: grid
measure: noise
seeds: 10
base:
  estimator: none
  plant: model
  duration_s: 400.0
parameters:
  robot: [paper-10.8x14x5.5, paper-16.2x22.2x8.3, paper-27x37x13.9, paper-75x98x38.9]
  noise_scale: [0.5, 1.0, 2.0]
figures: [final_translation_error_mm, final_rotation_error_deg]
