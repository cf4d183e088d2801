"""The architecture: an instant --help, layers that import only downward, one inference path (evaluate predicts
exactly what `predict` does). The light core install (no torch) is tests/test_core_install.py's."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from stereocalib.assets import example_files
from stereocalib.cli import main
from stereocalib.inference.calibrator import SHIPPED_DIR, Calibrator

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "stereocalib"
#: Layer of each top-level module/package (docs/design.md section 9): a module imports only from layers <= its own.
LAYERS = {
    "errors": 0, "atomic": 0, "_version": 0, "core": 1, "io": 2, "models": 3, "refine": 4, "inference": 5,
    "synth": 6, "datasets": 6, "training": 6, "evaluation": 6, "benchmark": 6, "viz": 6, "web": 6, "cli": 7,
    "__main__": 7,
}  # fmt: skip
#: Peer imports allowed inside layer 6, in one direction only (no cycles): importer -> imported.
PEERS = {("datasets", "synth"), ("training", "datasets"), ("training", "synth"), ("evaluation", "datasets"),
         ("evaluation", "synth"), ("benchmark", "evaluation"), ("benchmark", "synth"), ("benchmark", "training"),
         ("__main__", "cli"), ("atomic", "errors"), ("web", "viz")}  # fmt: skip


def test_help_imports_neither_torch_nor_numpy():
    code = "import sys\nfrom stereocalib.cli import build_parser\nbuild_parser()\nprint(sorted(sys.modules))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    loaded = set(eval(r.stdout))
    assert r.returncode == 0 and not loaded & {"torch", "numpy", "cv2", "pandas"}


def _imports(path: Path) -> set[str]:
    """Top-level stereocalib subpackages a source file imports (module level and inside functions)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + (
                [f"{node.module}.{a.name}" for a in node.names] if node.module == "stereocalib" else []
            )
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] == "stereocalib" and len(parts) > 1 and parts[1] in LAYERS:
                out.add(parts[1])
    return out


def test_layers_import_only_downward():
    bad = []
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE)
        own = rel.parts[0].removesuffix(".py")
        if own == "__init__":
            continue
        for imported in _imports(path) - {own}:
            if LAYERS[imported] > LAYERS[own] or (LAYERS[imported] == LAYERS[own] and (own, imported) not in PEERS):
                bad.append(f"{rel} imports {imported}")
    assert not bad, bad


def test_no_source_cites_a_document_outside_the_repository():
    offenders = [str(p.relative_to(ROOT)) for p in PACKAGE.rglob("*.py")
                 if "DESIGN" in p.read_text() or "../shared" in p.read_text()]  # fmt: skip
    assert not offenders and (ROOT / "docs" / "design.md").is_file()


def test_evaluate_predicts_exactly_what_predict_does(tmp_path):
    """The shipped model through `stereocalib evaluate` and through Calibrator.load().predict, pair by pair."""
    from stereocalib.synth.writer import pair_paths, write_dataset

    data = tmp_path / "data"
    write_dataset(data, "driving", 12, seed=11, size=(160, 72), split="frames", workers=1, progress=False)
    out = tmp_path / "eval"
    assert main(["evaluate", "--checkpoint", str(SHIPPED_DIR), "--data", str(data), "--split", "all",
                 "--out", str(out), "--quiet"]) == 0  # fmt: skip
    predictions = pd.read_csv(out / "predictions.csv", dtype={"id": str})
    assert len(predictions) == 12
    calibrator = Calibrator.load()
    for _, row in predictions.iterrows():
        paths = pair_paths(data, row["id"])
        result = calibrator.predict(paths["left"], paths["right"])
        values = result.values()
        for name in calibrator.names:
            # rel 1e-4; abs 1e-6 (px, m, rad) for values near 0, where batched and single passes round differently
            assert row[f"pred_{name}"] == pytest.approx(values[name], rel=1e-4, abs=1e-6), (row["id"], name)


def test_calibration_json_is_valid_json_with_nulls(tmp_path):
    files = example_files()
    result = Calibrator.load(tta=False).predict(np.asarray(Image.open(files["left"])), files["right"])
    text = json.dumps(result.to_json(), allow_nan=False)  # raises on NaN
    assert json.loads(text)["uncertainty"]["fx"] > 0 and result.sigma["fx"] > 0
    with pytest.raises(TypeError):
        result.sigma["fx"] = 0.0  # a Calibration is immutable
