# Ablation cell (bench/ablation.py): SN-CPL-A with 16 CPL points per sample (the reference pixel + 15 from the true disparity map).
method: abl-cpl-dense
arch: sn
shared: false
backbone: small
pretrained: false
loss: cpl-a
outputs: all          # all = 10 paper parameters + yaw, roll + X, Y, Z; paper = the paper's 13 (cvgl protocol)
points: 16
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
