# Ablation cell (bench/ablation.py): the remedies together: the ImageNet-initialised EfficientNet-Lite0 with the full training augmentation (photometric and the centred zoom).
base: abl-pretrained.yaml
method: fix-pretrained-augment
augment: full
