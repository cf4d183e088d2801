# Ablation cell (bench/ablation.py): the ImageNet-initialised EfficientNet-Lite0 (abl-pretrained) with the upper or lower part of half the training pairs flattened (augment.hide), so that it cannot read the field of view from the upper half alone.
method: fix-pretrained-hide
arch: sn
shared: false
backbone: efficientnet_lite0
pretrained: true
loss: baseline
outputs: all          # all = 10 paper parameters + yaw, roll + X, Y, Z; paper = the paper's 13 (cvgl protocol)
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
hide: 0.5             # probability of flattening the upper or lower part of a training pair (augment.hide)
recompute_bn: true
bn_batches: 200
seed: 0
num_workers: 0
cache: false
