# Ablation cell (bench/ablation.py): SN-Baseline whose backbone learns from fx, fy, pitch, height (tz) and baseline only; the other 10 outputs are probes (heads behind a stop-gradient).
method: abl-core-backbone
arch: sn
shared: false
backbone: small
pretrained: false
loss: baseline
outputs: all
probes: [u0, v0, disparity, tx, ty, yaw, roll, X, Y, Z]
points: 1             # CPL points per sample: 1 = the reference pixel; K > 1 adds K - 1 from the disparity map
min_disparity: 0.01   # px, guard before dividing by a disparity
input_size: [224, 112]
batch_size: 16
lr: 1.0e-3
weight_decay: 0.0
lr_schedule: onecycle    # constant = the paper's; one-cycle converges better in short CPU runs
max_epochs: 30
patience: 10           # early-stopping epochs on the validation split
mirror: true
recompute_bn: true
bn_batches: 200
seed: 0
num_workers: 0
cache: false
