"""EfficientNet-Lite0 (Tan & Le 2019, the "lite" variant: ReLU6, no squeeze-excitation) in plain PyTorch.

The layer names, order and shapes are timm's ``efficientnet_lite0`` (``conv_stem``, ``bn1``, ``blocks.S.B.*``,
``conv_head``, ``bn2``), so its state dicts load unchanged in both directions; ``tests/test_models.py`` checks
the outputs against timm's where timm is installed. Keeping our own copy means the shipped model, if it uses
this backbone, needs only torch to run (docs/design.md section 9: calibrating a pair needs no training extras).
"""

from __future__ import annotations

from torch import Tensor, nn

#: Stages as (block type, repeats, kernel, stride, expansion, output channels); "ds": depthwise-separable,
#: "ir": inverted residual (MobileNetV2). The first block of a stage has the stage's stride.
LITE0_STAGES = (
    ("ds", 1, 3, 1, 1, 16),
    ("ir", 2, 3, 2, 6, 24),
    ("ir", 2, 5, 2, 6, 40),
    ("ir", 3, 3, 2, 6, 80),
    ("ir", 3, 5, 1, 6, 112),
    ("ir", 4, 5, 2, 6, 192),
    ("ir", 1, 3, 1, 6, 320),
)
STEM_CHANNELS = 32
HEAD_CHANNELS = 1280


class BatchNormAct(nn.BatchNorm2d):
    """BatchNorm2d followed by ReLU6 (``act=True``) or nothing; its parameters are a plain BatchNorm2d's."""

    def __init__(self, channels: int, act: bool) -> None:
        super().__init__(channels)
        self.act = nn.ReLU6(inplace=True) if act else nn.Identity()

    def forward(self, x: Tensor) -> Tensor:
        return self.act(super().forward(x))


def _conv(c_in: int, c_out: int, kernel: int, stride: int = 1, groups: int = 1) -> nn.Conv2d:
    return nn.Conv2d(c_in, c_out, kernel, stride, padding=kernel // 2, groups=groups, bias=False)


class DepthwiseSeparable(nn.Module):
    """Depthwise k x k conv-BN-ReLU6, then pointwise 1x1 conv-BN; residual when shape is kept."""

    def __init__(self, c_in: int, c_out: int, kernel: int, stride: int) -> None:
        super().__init__()
        self.conv_dw = _conv(c_in, c_in, kernel, stride, groups=c_in)
        self.bn1 = BatchNormAct(c_in, act=True)
        self.conv_pw = _conv(c_in, c_out, 1)
        self.bn2 = BatchNormAct(c_out, act=False)
        self.residual = stride == 1 and c_in == c_out

    #: (convolution, the BatchNorm that follows it), for :func:`stereocalib.models.backbones.fold_batchnorm`.
    CONV_BN = (("conv_dw", "bn1"), ("conv_pw", "bn2"))

    def forward(self, x: Tensor) -> Tensor:
        y = self.bn2(self.conv_pw(self.bn1(self.conv_dw(x))))
        return x + y if self.residual else y


class InvertedResidual(nn.Module):
    """1x1 expansion conv-BN-ReLU6, depthwise k x k conv-BN-ReLU6, 1x1 projection conv-BN; residual when
    shape is kept."""

    def __init__(self, c_in: int, c_out: int, kernel: int, stride: int, expansion: int) -> None:
        super().__init__()
        mid = c_in * expansion
        self.conv_pw = _conv(c_in, mid, 1)
        self.bn1 = BatchNormAct(mid, act=True)
        self.conv_dw = _conv(mid, mid, kernel, stride, groups=mid)
        self.bn2 = BatchNormAct(mid, act=True)
        self.conv_pwl = _conv(mid, c_out, 1)
        self.bn3 = BatchNormAct(c_out, act=False)
        self.residual = stride == 1 and c_in == c_out

    CONV_BN = (("conv_pw", "bn1"), ("conv_dw", "bn2"), ("conv_pwl", "bn3"))

    def forward(self, x: Tensor) -> Tensor:
        y = self.bn1(self.conv_pw(x))
        y = self.bn3(self.conv_pwl(self.bn2(self.conv_dw(y))))
        return x + y if self.residual else y


class EfficientNetLite0(nn.Module):
    """Image (B, in_channels, H, W), already normalised -> globally average-pooled features (B, 1280)."""

    out_features = HEAD_CHANNELS
    CONV_BN = (("conv_stem", "bn1"), ("conv_head", "bn2"))

    def __init__(self, in_channels: int = 3) -> None:
        super().__init__()
        self.conv_stem = _conv(in_channels, STEM_CHANNELS, 3, stride=2)
        self.bn1 = BatchNormAct(STEM_CHANNELS, act=True)
        stages: list[nn.Module] = []
        c = STEM_CHANNELS
        for kind, repeats, kernel, stride, expansion, c_out in LITE0_STAGES:
            blocks: list[nn.Module] = []
            for i in range(repeats):
                s = stride if i == 0 else 1
                if kind == "ds":
                    blocks.append(DepthwiseSeparable(c, c_out, kernel, s))
                else:
                    blocks.append(InvertedResidual(c, c_out, kernel, s, expansion))
                c = c_out
            stages.append(nn.Sequential(*blocks))
        self.blocks = nn.Sequential(*stages)
        self.conv_head = _conv(c, HEAD_CHANNELS, 1)
        self.bn2 = BatchNormAct(HEAD_CHANNELS, act=True)
        self._init_weights()

    def _init_weights(self) -> None:
        """He-normal convolutions (fan-out), unit BatchNorm: the start for ``pretrained: false``."""
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, x: Tensor) -> Tensor:
        x = self.bn2(self.conv_head(self.blocks(self.bn1(self.conv_stem(x)))))
        return x.mean((2, 3))
