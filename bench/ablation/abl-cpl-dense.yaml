# Ablation cell (bench/ablation.py): SN-CPL-A with 16 CPL points per sample (the reference pixel + 15 from the true disparity map).
base: sn-cpl-a
method: abl-cpl-dense
points: 16
