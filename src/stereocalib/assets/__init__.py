"""Package data: the method configs, the bundled example pair and the paper's tables (no code but the paths)."""

from __future__ import annotations

from importlib import resources


def example_files() -> dict[str, str]:
    """Paths of the bundled example: left.png, right.png and its true camera.json (a 448x224 synthetic pair)."""
    root = resources.files("stereocalib.assets").joinpath("example")
    return {name: str(root.joinpath(f"{name}.{ext}")) for name, ext in
            (("left", "png"), ("right", "png"), ("camera", "json"))}  # fmt: skip
