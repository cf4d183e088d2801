# Ablation cell (bench/ablation.py): SN-Baseline predicting the 11 rig parameters only (no reference-pixel disparity, X, Y, Z).
base: sn-baseline
method: abl-rig-outputs
outputs: rig
