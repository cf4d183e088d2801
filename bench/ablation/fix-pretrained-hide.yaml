# Ablation cell (bench/ablation.py): the ImageNet-initialised EfficientNet-Lite0 (abl-pretrained) with the upper or lower part of half the training pairs flattened (augment.hide), so that it cannot read the field of view from the upper half alone.
base: abl-pretrained.yaml
method: fix-pretrained-hide
hide: 0.5
