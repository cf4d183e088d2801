"""Train/validation/test splits of a synthetic dataset (docs/design.md section 3).

Two protocols:

- ``frames`` (the paper's): pairs are split at random, so every rig configuration (episode) appears in training.
- ``episodes``: whole rig configurations are split, so the test rigs are never seen in training. A configuration
  is an episode for presets that draw a new rig per episode (``driving``), and the fixed configuration an episode
  cycles through for presets that reuse rigs (``cvgl``: episodes c, c + 50, ... share one rig and one split).

Both deal the key (the pair index for ``frames``, the configuration for ``episodes``) in consecutive blocks of
:data:`BLOCK` = 10 keys: a permutation drawn from (seed, protocol, block) sends 8 keys of each block to ``train``,
1 to ``val`` and 1 to ``test``. So the split is exactly 80/10/10 over every complete block, validation and test
are always disjoint, and the split of a pair depends only on the seed, the protocol and its own key, never on how
many pairs were requested. The one unavoidable dependence: a dataset holding only part of a block (fewer than 10
pairs, or fewer than 10 configurations for ``episodes``) has the proportions of that part, and may lack a val or a test
pair altogether.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from stereocalib.errors import StereocalibError

SPLIT_PROTOCOLS: tuple[str, ...] = ("frames", "episodes")
SPLITS: tuple[str, ...] = ("train", "val", "test")
#: Keys per block and how many of each block go to each split (in SPLITS order).
BLOCK = 10
SHARES: tuple[int, ...] = (8, 1, 1)

#: Salt separating the split's random stream from the renderer's use of the same seed.
_SALT = 0x5B117


def check_protocol(protocol: str) -> str:
    if protocol not in SPLIT_PROTOCOLS:
        raise StereocalibError(f"unknown split protocol {protocol!r}; choose one of {', '.join(SPLIT_PROTOCOLS)}")
    return protocol


def _block_splits(seed: int, protocol: str, block: int) -> np.ndarray:
    """The split name of each of the BLOCK keys of one block."""
    rng = np.random.default_rng([_SALT, seed, SPLIT_PROTOCOLS.index(protocol), block])
    names = np.repeat(np.array(SPLITS), SHARES)
    return names[rng.permutation(BLOCK)]


def assign_splits(protocol: str, seed: int, indices: Sequence[int], configs: Sequence[int]) -> list[str]:
    """The split ("train", "val" or "test") of each pair, given its index and its rig configuration.

    ``configs``: per pair, the configuration of its episode (``Preset.config_of(episode)``); non-negative ints.
    """
    check_protocol(protocol)
    if len(indices) != len(configs):
        raise ValueError("assign_splits: indices and configs differ in length")
    keys = [int(k) for k in (indices if protocol == "frames" else configs)]
    if any(k < 0 for k in keys):
        raise ValueError("assign_splits: indices and configs must be non-negative")
    blocks: dict[int, np.ndarray] = {}
    out = []
    for k in keys:
        block = k // BLOCK
        if block not in blocks:
            blocks[block] = _block_splits(seed, protocol, block)
        out.append(str(blocks[block][k % BLOCK]))
    return out
