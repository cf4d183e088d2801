# Average-FoV (the paper's first comparison, Workman et al.): predicts the training-set mean of every output
# (arithmetic mean; fx, fy, u0, v0 and disparity per image side, so it holds at any resolution). No images used,
# no optimisation: `stereocalib train` only fits the mean.
method: average
arch: average
loss: baseline
outputs: all
