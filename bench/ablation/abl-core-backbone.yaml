# Ablation cell (bench/ablation.py): SN-Baseline whose backbone learns from fx, fy, pitch, height (tz) and baseline only; the other 10 outputs are probes (heads behind a stop-gradient).
base: sn-baseline
method: abl-core-backbone
probes: [u0, v0, disparity, tx, ty, yaw, roll, X, Y, Z]
