# Ablation cell (bench/ablation.py): SN-Baseline with the paper's constant learning rate instead of one-cycle.
base: sn-baseline
method: abl-constant-lr
lr_schedule: constant
