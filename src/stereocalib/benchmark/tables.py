"""The benchmark's tables: the paper's Table 1 (NMAE per parameter) and Table 4 (HFoV accuracy at 0..5 deg)
for each protocol, from the committed ``metrics.json`` cells, with the paper's published numbers beside."""

from __future__ import annotations

import json
from pathlib import Path

from stereocalib.atomic import atomic_write_text
from stereocalib.benchmark.paper import published
from stereocalib.benchmark.protocols import PAPER_METHODS, PROTOCOLS
from stereocalib.core.params import PAPER_PARAMS
from stereocalib.evaluation.metrics import metrics_table_markdown


def load_results(results: Path) -> dict[str, dict[str, dict]]:
    """``{protocol: {method: metrics}}`` of every ``<results>/<protocol>/<method>/metrics.json`` (benchmark protocols
    only: other studies keep their own folders beside them, e.g. ``bench/results/ablation``)."""
    out: dict[str, dict[str, dict]] = {}
    for path in sorted(Path(results).glob("*/*/metrics.json")):
        if path.parent.parent.name not in PROTOCOLS:
            continue
        out.setdefault(path.parent.parent.name, {})[path.parent.name] = json.loads(path.read_text())
    order = {m: i for i, m in enumerate(PAPER_METHODS)}
    return {p: dict(sorted(ms.items(), key=lambda kv: (order.get(kv[0], len(order)), kv[0]))) for p, ms in out.items()}


def _cell_line(results: Path, protocol: str, methods: dict) -> str:
    infos = [results / protocol / m / "cell.json" for m in methods]
    infos = [json.loads(p.read_text()) for p in infos if p.exists()]
    if not infos:
        return ""
    i = next((x for x in infos if x.get("backbone")), infos[0])  # a trained row (shipped and geometric have none)
    n = next(iter(methods.values())).get("n")
    return (
        f"Data: `{protocol}` ({i['description']}); {i['pairs']} pairs generated at {i['image_size'] or 'default'}"
        f" px, test n = {n}; backbone `{i['backbone']}`, at most {i['max_epochs']} epochs, seed {i['seed']} "
        f"(run size `{i['size']}`). Commands per cell in `{protocol}/<method>/cell.json`.\n"
    )


#: The headline columns: (metrics key, parameter, header, scale).
HEADLINE = (
    ("nmae", "fx", "fx NMAE", 1.0),
    ("hfov_acc", "5", "HFoV within 5 deg", 1.0),
    ("median_ae", "pitch", "pitch median [deg]", 1.0),
    ("median_ae", "tz", "height median [cm]", 100.0),
    ("median_ae", "baseline", "baseline median [cm]", 100.0),
    ("median_ae", "roll", "roll median [deg]", 1.0),
)


def headline_table(methods: dict[str, dict]) -> str:
    """A compact Markdown table of the headline numbers per method ("-": not estimated by that method)."""
    lines = ["| method | " + " | ".join(h for _, _, h, _ in HEADLINE) + " |", "|---|" + "---|" * len(HEADLINE)]
    for name, m in methods.items():
        cells = []
        for key, param, _, scale in HEADLINE:
            v = m.get(key, {}).get(param)
            cells.append("-" if v is None else f"{v * scale:.3g}" if scale == 1.0 else f"{v * scale:.1f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def protocol_tables(results: Path, protocol: str, methods: dict[str, dict]) -> str:
    """Markdown for one protocol: NMAE (ours), NMAE in the paper's variant, HFoV accuracy, AUC and MAE."""
    params = [p for p in PAPER_PARAMS + ("yaw", "roll") if any(m["nmae"].get(p) is not None for m in methods.values())]
    parts = [f"## {protocol}\n", _cell_line(results, protocol, methods), "\n", headline_table(methods)]
    parts += [
        "\n**Table 1: NMAE per parameter** (MAE / mean |y|; lower is better)\n\n",
        metrics_table_markdown(methods, params, "nmae"),
    ]
    parts += [
        "\n**Table 4: HFoV accuracy** (fraction of test pairs with HFoV error <= t degrees)\n\n",
        metrics_table_markdown(methods, [str(t) for t in range(6)], "hfov_acc"),
    ]
    parts += [
        "\n**AUC of the HFoV error** at 1/5/10 degrees\n\n",
        metrics_table_markdown(methods, ["1", "5", "10"], "auc"),
    ]
    parts += ["\n**MAE in real units** (angles in degrees)\n\n", metrics_table_markdown(methods, params, "mae")]
    parts += [
        "\n**Median absolute error** (angles in degrees)\n\n",
        metrics_table_markdown(methods, params, "median_ae"),
    ]
    paper_data = PROTOCOLS[protocol].paper_data if protocol in PROTOCOLS else None
    if paper_data:
        ours = {m: {"nmae_paper": v["nmae_paper"]} for m, v in methods.items()}
        theirs = {f"paper: {m}": {"nmae_paper": v} for m, v in published("nmae", paper_data).items()}
        parts += [
            "\n**Beside the paper** (NMAE in the authors' variant: signed mean, truncated to 3 decimals; the "
            "paper's rows are its Table 1 on CARLA CVGL data, ours are on our synthetic `cvgl` preset)\n\n",
            metrics_table_markdown({**ours, **theirs}, [p for p in PAPER_PARAMS if p in params], "nmae_paper"),
        ]
        theirs_acc = {f"paper: {m}": {"hfov_acc": v} for m, v in published("hfov_acc", paper_data).items()}
        parts += [
            "\nThe paper's Table 4 (its thresholds are radians computed as degrees, docs/design.md section 2):\n\n",
            metrics_table_markdown(theirs_acc, [str(t) for t in range(6)], "hfov_acc"),
        ]
    return "".join(parts)


#: (flattered protocol, honest protocol) pairs that differ only in the split: same preset, same renders.
SPLIT_PAIRS = (("driving-frames", "driving-episodes"),)


def split_gap_table(frames: dict[str, dict], episodes: dict[str, dict]) -> str:
    """Markdown: per method in both protocols, the mean NMAE over the paper parameters it estimates and the
    headline errors under each split, and how many times larger the episodes error is (the frames flattery)."""
    lines = [
        "| method | mean NMAE frames | mean NMAE episodes | x | fx NMAE frames | fx NMAE episodes "
        "| pitch med frames [deg] | pitch med episodes [deg] | height med frames [cm] | height med episodes [cm] "
        "| baseline med frames [cm] | baseline med episodes [cm] |",
        "|---|" + "---|" * 11,
    ]

    def mean_nmae(m: dict) -> float | None:
        values = [m["nmae"][p] for p in PAPER_PARAMS if m["nmae"].get(p) is not None]  # None: given or not estimated
        return sum(values) / len(values) if values else None

    def fmt(v: float | None, scale: float = 1.0) -> str:
        return "-" if v is None else f"{v * scale:.3g}"

    for method in (m for m in frames if m in episodes):
        f, e = frames[method], episodes[method]
        a, b = mean_nmae(f), mean_nmae(e)
        ratio = "-" if a is None or b is None or a == 0 else f"{b / a:.2f}"
        cells = [fmt(a), fmt(b), ratio, fmt(f["nmae"].get("fx")), fmt(e["nmae"].get("fx"))]
        for param, scale in (("pitch", 1.0), ("tz", 100.0), ("baseline", 100.0)):
            cells += [fmt(f["median_ae"].get(param), scale), fmt(e["median_ae"].get(param), scale)]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def protocol_figures(results: Path, protocol: str, methods: dict[str, dict]) -> str:
    """``<protocol>/nmae.png`` (NMAE bars of every method), ``<protocol>/hfov_accuracy.png`` over every method that
    estimates fx (from the cells' predictions.csv), plus any cell figures missing (cells evaluated before figures
    existed); returns the Markdown image lines."""
    import pandas as pd

    from stereocalib.evaluation.plots import evaluation_figures, hfov_accuracy_curve, hfov_errors_deg, nmae_bars

    errors = {}
    for method in methods:
        cell = results / protocol / method
        if not (cell / "predictions.csv").exists():
            continue
        predictions = pd.read_csv(cell / "predictions.csv", dtype={"id": str})
        given = methods[method].get("given", ())
        if not (cell / "scatter.png").exists():
            evaluation_figures(predictions, cell, method, given)
        if "fx" not in given and "pred_fx" in predictions and predictions["pred_fx"].notna().any():
            errors[method] = hfov_errors_deg(predictions)
    lines = ""
    if methods:
        nmae = {m: {p: v["nmae"].get(p) for p in PAPER_PARAMS} for m, v in methods.items()}
        nmae_bars(nmae, results / protocol / "nmae.png", title=f"NMAE per parameter, {protocol}")
        lines += f"\n![NMAE per parameter, {protocol}]({protocol}/nmae.png)\n"
    if errors:
        hfov_accuracy_curve(errors, results / protocol / "hfov_accuracy.png", title=f"HFoV accuracy, {protocol}")
        lines += f"\n![HFoV accuracy, {protocol}]({protocol}/hfov_accuracy.png)\n"
    return lines


def write_tables(results: Path) -> Path:
    """Write ``<results>/tables.md`` (and the protocol figures) for every protocol with results; return its path."""
    results = Path(results)
    body = ["# Benchmark results\n\nGenerated by `stereocalib benchmark` from the `metrics.json` of each cell.\n\n"]
    loaded = load_results(results)
    for protocol, methods in loaded.items():
        body.append(protocol_tables(results, protocol, methods) + protocol_figures(results, protocol, methods) + "\n")
    for flattered, honest in SPLIT_PAIRS:
        if flattered in loaded and honest in loaded:
            body.append(
                f"## `{flattered}` vs `{honest}`: what the random-frame split hides\n\nSame preset and renders, "
                "only the split differs (x = how many times larger the error is on unseen rigs).\n\n"
                + split_gap_table(loaded[flattered], loaded[honest])
                + "\n"
            )
    path = results / "tables.md"
    atomic_write_text(path, "".join(body))
    return path
