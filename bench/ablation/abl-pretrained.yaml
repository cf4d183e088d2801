# Ablation cell (bench/ablation.py): SN-Baseline on an ImageNet-initialised EfficientNet-Lite0 (weights from its PyPI package).
base: sn-baseline
method: abl-pretrained
backbone: efficientnet_lite0
pretrained: true
