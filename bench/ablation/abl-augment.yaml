# Ablation cell (bench/ablation.py): SN-Baseline with the full training augmentation (photometric and the centred zoom).
base: sn-baseline
method: abl-augment
augment: full
