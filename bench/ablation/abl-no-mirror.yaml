# Ablation cell (bench/ablation.py): SN-Baseline without the mirror-and-swap augmentation.
base: sn-baseline
method: abl-no-mirror
mirror: false
