# Deep-Homo (DeTone et al.'s HomographyNet, the paper's second comparison): the two grey images stacked, eight
# 3x3 conv layers 64-64-64-64-128-128-128-128 with BatchNorm, 2x2 max-pool after each of the first three pairs,
# dropout, Dense 1024, then one dense layer to all outputs; trained with MAE on the direct outputs.
method: deep-homo
arch: sn
backbone: homographynet
head: linear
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
