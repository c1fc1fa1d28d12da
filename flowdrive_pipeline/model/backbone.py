"""ResNet-style backbones for the camera and the LiDAR BEV (He et al. 2016, as TransFuser uses).

Written in torch (no torchvision). ResNet-34 is `widths=(64, 128, 256, 512)`,
`depths=(3, 4, 6, 3)`. A timm ResNet can replace it when timm is installed
(`backbone = "timm:resnet34"`); both expose the same stem + 4 stages so the fusion can interleave
GPT blocks between stages.
"""

from __future__ import annotations

from torch import Tensor, nn

from flowdrive_pipeline.errors import ConfigError


class BasicBlock(nn.Module):
    """Two 3x3 convs with a residual (ResNet-18/34 block)."""

    def __init__(self, in_ch: int, out_ch: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_ch, out_ch, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_ch)
        self.conv2 = nn.Conv2d(out_ch, out_ch, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_ch)
        self.shortcut: nn.Module = nn.Identity()
        if stride != 1 or in_ch != out_ch:
            self.shortcut = nn.Sequential(
                nn.Conv2d(in_ch, out_ch, 1, stride, bias=False), nn.BatchNorm2d(out_ch)
            )

    def forward(self, x: Tensor) -> Tensor:
        out = self.bn1(self.conv1(x)).relu()
        out = self.bn2(self.conv2(out))
        return (out + self.shortcut(x)).relu()


class ResNetBackbone(nn.Module):
    """Stem (/4) and four stages (/4, /8, /16, /32) of a ResNet."""

    def __init__(self, in_chans: int, widths: tuple[int, ...], depths: tuple[int, ...]) -> None:
        super().__init__()
        stem_width = widths[0]
        self.stem = nn.Sequential(
            nn.Conv2d(in_chans, stem_width, 7, 2, 3, bias=False),
            nn.BatchNorm2d(stem_width),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(3, 2, 1),
        )
        stages = []
        in_ch = stem_width
        for i, (width, depth) in enumerate(zip(widths, depths, strict=True)):
            blocks = [BasicBlock(in_ch, width, 1 if i == 0 else 2)]
            blocks += [BasicBlock(width, width, 1) for _ in range(depth - 1)]
            stages.append(nn.Sequential(*blocks))
            in_ch = width
        self.stages = nn.ModuleList(stages)
        self.widths = tuple(widths)


class TimmResNetBackbone(nn.Module):
    """A timm ResNet split into the same stem + 4 stages (optional extra `timm`)."""

    def __init__(self, name: str, in_chans: int, pretrained: bool = False) -> None:
        super().__init__()
        try:
            import timm
        except ModuleNotFoundError as exc:
            raise ConfigError(f"backbone timm:{name} needs `pip install timm`") from exc
        net = timm.create_model(name, pretrained=pretrained, in_chans=in_chans)
        if not all(hasattr(net, a) for a in ("conv1", "bn1", "layer1", "layer4")):
            raise ConfigError(f"timm model {name} is not a ResNet (conv1/bn1/layer1..4)")
        self.stem = nn.Sequential(net.conv1, net.bn1, net.act1, net.maxpool)
        self.stages = nn.ModuleList([net.layer1, net.layer2, net.layer3, net.layer4])
        self.widths = tuple(int(info["num_chs"]) for info in net.feature_info[1:5])


def build_backbone(
    name: str, in_chans: int, widths: tuple[int, ...], depths: tuple[int, ...]
) -> nn.Module:
    """`resnet` (configurable widths/depths) or `timm:<resnet name>`."""
    if name == "resnet":
        return ResNetBackbone(in_chans, widths, depths)
    if name.startswith("timm:"):
        return TimmResNetBackbone(name.removeprefix("timm:"), in_chans)
    raise ConfigError(f"unknown backbone {name!r} (resnet or timm:<name>)")
