"""Benchmark protocols (docs/design.md section 7) and the two run sizes.

A protocol fixes the data (preset, split protocol, towns) and how the test pairs are shown to the model;
a size fixes how much data, which backbone and how many epochs. Several protocols share one generated
dataset when their preset and split protocol agree.
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: Methods in the paper's table order, then ours.
PAPER_METHODS = (
    "average",
    "deep-homo",
    "deep-calib",
    "mn-baseline",
    "mn-cpl-u",
    "mn-cpl-a",
    "sn-baseline",
    "sn-cpl-u",
    "sn-cpl-a",
)


@dataclass(frozen=True)
class Protocol:
    """One benchmark protocol: which data, which split, extra train/evaluate options."""

    name: str
    preset: str
    split: str
    description: str
    paper_data: str | None = None  # the paper's table this protocol sits beside (paper.TABLES key)
    train_args: tuple[str, ...] = ()
    eval_args: tuple[str, ...] = ()


PROTOCOLS: dict[str, Protocol] = {
    p.name: p
    for p in (
        Protocol(
            "cvgl-frames",
            "cvgl",
            "frames",
            "cvgl preset (2 towns x 25 rigs, CVGL labels), the paper's random-frame split",
            paper_data="cvgl",
        ),
        Protocol("driving-episodes", "driving", "episodes", "driving preset, test rigs never seen in training"),
        Protocol(
            "driving-frames",
            "driving",
            "frames",
            "driving preset, the paper's random-frame split (every rig seen in training): the control that shows "
            "how much the frames protocol flatters a method",
        ),
        Protocol(
            "cross-town",
            "driving",
            "episodes",
            "driving preset, trained on town 1, tested on town 2",
            train_args=("--towns", "1"),
            eval_args=("--towns", "2"),
        ),
        Protocol(
            "synth-right",
            "driving",
            "episodes",
            "driving preset; test right views synthesised from the left image and its disparity "
            "(the paper's real-data protocol)",
            eval_args=("--synth-right",),
        ),
    )
}


@dataclass(frozen=True)
class RunSize:
    """How big a benchmark run is: pairs generated per dataset, image size, backbone, epochs."""

    name: str
    pairs: int
    size: dict[str, str] = field(default_factory=dict)  # preset -> "WxH" (empty: the preset's default)
    backbone: str = "small"
    input_size: dict[str, str] = field(default_factory=dict)  # preset -> network input WxH (empty: the config's)
    method_input_size: dict[str, dict[str, str]] = field(default_factory=dict)  # method -> preset -> WxH override
    max_epochs: int = 20
    batch_size: int = 32

    def network_input(self, method: str, preset: str) -> str | None:
        """The network input size "WxH" a method trains at on a preset (None: the config's own)."""
        return self.method_input_size.get(method, {}).get(preset, self.input_size.get(preset))


SIZES: dict[str, RunSize] = {
    # `--quick`: every method on every chosen protocol in about 15 minutes on 2 cores.
    "quick": RunSize(
        "quick",
        pairs=400,
        size={"driving": "96x48", "cvgl": "64x64"},
        input_size={"driving": "96x48", "cvgl": "64x64"},
        max_epochs=2,
    ),
    # The committed run: sized to finish within a few hours on 2 cores in the background.
    # Rendered at the presets' sizes, seen by the network at 128x64 (driving) and 112x112 (cvgl): the `small`
    # MN trains at about 150 pairs/s at 128x64 on 2 cores, and two cells run side by side with
    # one thread each at about 45 pairs/s: 12 epochs of 4,800 pairs take about 25 minutes a cell.
    # Deep-Homo's HomographyNet keeps full resolution through its first conv pairs (64 channels): about 17x the
    # small SN's cost per pixel (1.9 s per batch of 32 at 128x64 on one thread), so it sees half the side length.
    "full": RunSize(
        "full",
        pairs=6000,
        size={"driving": "224x112", "cvgl": "112x112"},
        input_size={"driving": "128x64", "cvgl": "112x112"},
        method_input_size={"deep-homo": {"driving": "64x32", "cvgl": "56x56"}},
        max_epochs=12,
    ),
}
