# Deep-Calib (Bogdan et al.'s SingleNet, the paper's third comparison): the left image only, one backbone
# (Inception-v3 in the paper; the run's backbone here, `--backbone` to choose), all outputs, MAE loss.
method: deep-calib
arch: single
backbone: small
pretrained: false
loss: baseline
outputs: all
input_size: [224, 112]
batch_size: 16
lr: 1.0e-3
lr_schedule: onecycle
max_epochs: 30
patience: 10
mirror: true
recompute_bn: true
