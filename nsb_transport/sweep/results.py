"""A sweep's results: the table (CSV and Parquet), the report and the plots.

One row per sample (``table_rows``): ``sample``, ``seed``, ``attempt``, ``rejections``, ``status``
(passed, failed, diverged, error, skipped), ``passed``, ``exit_status``, ``error``,
``wall_time_s``, ``sim_time_s``, ``real_time_factor``; every sampled parameter under its dotted
name (``fleet.count``, ``payload.mass``: a column name with a dot is a parameter); the main
metrics (``MAIN_METRICS`` and ``clearance_min_m``); each check's status
(``check_<name>``: passed, failed, not_applicable) and value (``check_<name>_value``).
"""

from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq

from nsb_transport.sweep.worker import (
    STATUS_DIVERGED,
    STATUS_ERROR,
    STATUS_FAILED,
    STATUS_PASSED,
    STATUS_SKIPPED,
)

RAN_STATUSES = (STATUS_PASSED, STATUS_FAILED, STATUS_DIVERGED, STATUS_ERROR)
"""Outcomes of a sample that was run (the success rate's denominator)."""
PARAMETER_BINS = 5
"""Equal-width bins of a numeric parameter in the report (fewer distinct values: one row each)."""
INTEGER_VALUES_MAX = 12
"""An integer parameter with at most this many distinct values gets one report row per value."""
WORST_CASES = 5
"""Samples listed per main metric in the report."""


@dataclass(frozen=True)
class Metric:
    """A main metric: table ``column``, its ``keys`` path in summary.json, and whether high
    values are the bad ones (``high_is_worse``)."""

    column: str
    keys: tuple[str, ...]
    high_is_worse: bool


MAIN_METRICS = (
    Metric("path_rms_outside_m", ("path_error_m", "rms_outside_zones"), True),
    Metric("path_error_max_m", ("path_error_m", "max"), True),
    Metric("formation_rms_m", ("formation_error_m", "rms"), True),
    Metric("share_error_max_pp", ("load_share_error_pp", "max"), True),
    Metric("distance_min_m", ("distance", "min_xy_m"), False),
    Metric("contacts", ("contacts", "count"), True),
    Metric("path_progress", ("path_progress",), False),
)
CLEARANCE = Metric("clearance_min_m", ("clearance_m", "min"), False)
"""Smallest clearance of any body class to any obstacle [m] (null without obstacles)."""
METRICS = (*MAIN_METRICS, CLEARANCE)


def _lookup(summary: dict, keys: tuple[str, ...]) -> Any:
    node: Any = summary
    for key in keys:
        if not isinstance(node, dict):
            return None
        node = node.get(key)
    return node


def metric_value(summary: dict | None, metric: Metric) -> float | None:
    """``metric`` of a run's summary (None when it has none)."""
    if summary is None:
        return None
    value = _lookup(summary, metric.keys)
    if metric is CLEARANCE:
        finite = [v for v in (value or {}).values() if isinstance(v, int | float)]
        return min(finite) if finite else None
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else None


def check_status(check: dict) -> str:
    """A check's status; summaries without ``status`` say only ``passed``."""
    if "status" in check:
        return str(check["status"])
    return "passed" if check.get("passed") else "failed"


def table_rows(records: list[dict]) -> list[dict[str, Any]]:
    """One row per sample record (``worker.run_task`` results), in sample order."""
    rows = []
    for record in sorted(records, key=lambda r: r["index"]):
        summary = record.get("summary")
        row: dict[str, Any] = {
            "sample": record["index"],
            "seed": record["seed"],
            "attempt": record["attempt"],
            "rejections": len(record["rejections"]),
            "status": record["status"],
            "passed": record["status"] == STATUS_PASSED if record["status"] in RAN_STATUSES else None,
            "exit_status": record["exit_status"],
            "error": record["error"],
            "wall_time_s": record["wall_time_s"],
            "sim_time_s": summary.get("sim_time_s") if summary else None,
            "real_time_factor": summary.get("real_time_factor") if summary else None,
        }
        row.update(record["parameters"])
        for metric in METRICS:
            row[metric.column] = metric_value(summary, metric)
        for name, check in (summary or {}).get("checks", {}).items():
            row[f"check_{name}"] = check_status(check)
            row[f"check_{name}_value"] = check.get("value")
        rows.append(row)
    return rows


def _column_type(values: list[Any]) -> pa.DataType:
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.bool_()
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64()
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        return pa.float64()
    return pa.string()


def _cell(value: Any, kind: pa.DataType) -> Any:
    if value is None:
        return None
    if kind == pa.string():
        return value if isinstance(value, str) else json.dumps(value)
    if kind == pa.float64():
        return float(value)
    return value


def results_table(rows: list[dict[str, Any]]) -> pa.Table:
    """The rows as a table; each column one type (bool, int64, float64, else string)."""
    names: list[str] = []
    for row in rows:
        names += [name for name in row if name not in names]
    columns = {}
    for name in names:
        values = [row.get(name) for row in rows]
        kind = _column_type(values)
        columns[name] = pa.array([_cell(v, kind) for v in values], type=kind)
    return pa.table(columns) if columns else pa.table({"sample": pa.array([], pa.int64())})


def write_table(table: pa.Table, out_dir: Path) -> tuple[Path, Path]:
    """results.csv and results.parquet in ``out_dir``."""
    csv_path, parquet_path = out_dir / "results.csv", out_dir / "results.parquet"
    pa_csv.write_csv(table, csv_path)
    pq.write_table(table, parquet_path)
    return csv_path, parquet_path


def parameter_columns(rows: list[dict[str, Any]]) -> list[str]:
    """The sampled parameters that vary over ``rows`` (columns with a dot in their name)."""
    names: list[str] = []
    for row in rows:
        names += [name for name in row if "." in name and name not in names]
    return [n for n in names if len({json.dumps(r.get(n)) for r in rows if r.get(n) is not None}) > 1]


def _bins(rows: list[dict[str, Any]], column: str) -> list[tuple[str, list[dict]]]:
    """(label, rows) per value, or per equal-width bin of a numeric column."""
    present = [r for r in rows if r.get(column) is not None]
    values = [r[column] for r in present]
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
    distinct = sorted(set(values), key=lambda v: (str(type(v)), v))
    few_integers = all(isinstance(v, int) for v in values) and len(distinct) <= INTEGER_VALUES_MAX
    if not numeric or few_integers or len(distinct) <= PARAMETER_BINS:
        return [(_fmt(v), [r for r in present if r[column] == v]) for v in distinct]
    low, high = min(values), max(values)
    width = (high - low) / PARAMETER_BINS
    groups: list[tuple[str, list[dict]]] = []
    for b in range(PARAMETER_BINS):
        a, z = low + b * width, low + (b + 1) * width
        last = b == PARAMETER_BINS - 1
        members = [r for r in present if a <= r[column] < z or (last and r[column] == high)]
        groups.append((f"{a:.3g} - {z:.3g}", members))
    return groups


def _rate(rows: list[dict]) -> str:
    ran = [r for r in rows if r["status"] in RAN_STATUSES]
    if not ran:
        return "-"
    passed = sum(r["status"] == STATUS_PASSED for r in ran)
    return f"{passed}/{len(ran)} ({100.0 * passed / len(ran):.0f} %)"


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return "-" if math.isnan(value) else f"{value:.4g}"
    return "-" if value is None else str(value)


def write_report(records: list[dict], meta: dict, out_dir: Path, planned: int) -> Path:
    """report.md: outcome, success rate overall and per parameter bin, checks, rejections,
    worst cases by the main metrics, failed samples."""
    rows = table_rows(records)
    by_status = Counter(r["status"] for r in rows)
    lines = [
        f"# Sweep `{meta['family']}`",
        "",
        f"Family `{meta['source']}` (seed {meta['seed']}), {planned} samples planned, "
        f"{len(rows)} finished, {planned - len(rows)} not run. Backend: {meta['backend']}.",
        "",
        "## Outcome",
        "",
        f"**Success rate: {_rate(rows)}** of the samples that ran (every applicable check passed).",
        "",
        "| passed | failed a check | diverged | error | skipped (no valid draw) | not run |",
        "|---:|---:|---:|---:|---:|---:|",
        f"| {by_status[STATUS_PASSED]} | {by_status[STATUS_FAILED]} | {by_status[STATUS_DIVERGED]} | "
        f"{by_status[STATUS_ERROR]} | {by_status[STATUS_SKIPPED]} | {planned - len(rows)} |",
        "",
    ]
    wall = [r["wall_time_s"] for r in rows if r["wall_time_s"] is not None]
    sim = [r["sim_time_s"] for r in rows if r["sim_time_s"] is not None]
    if wall:
        lines += [
            f"Sample wall time {sum(wall):.0f} s in all (mean {sum(wall) / len(wall):.1f} s, "
            f"max {max(wall):.1f} s) for {sum(sim):.0f} s simulated.",
            "",
        ]
    rejections = [m for record in records for m in record["rejections"]]
    lines += [
        "## Rejected draws",
        "",
        f"The scenario loader rejected {len(rejections)} draws; {by_status[STATUS_SKIPPED]} samples "
        f"were skipped after {meta['max_attempts']} rejected draws.",
        "",
    ]
    if rejections:
        keys = Counter(m.split(": ")[1] if m.count(": ") >= 2 else m for m in rejections)
        lines += ["| key | rejections | example |", "|---|---:|---|"]
        for key, count in keys.most_common():
            example = next(m for m in rejections if key in m).replace("|", "/")
            lines.append(f"| `{key}` | {count} | {example} |")
        lines.append("")
    checks = sorted({c for r in rows for c in r if c.startswith("check_") and not c.endswith("_value")})
    if checks:
        lines += ["## Checks", "", "| check | passed | failed | not applicable |", "|---|---:|---:|---:|"]
        for c in checks:
            counts = Counter(r.get(c) for r in rows if r.get(c) is not None)
            lines.append(
                f"| {c[6:]} | {counts['passed']} | {counts['failed']} | {counts['not_applicable']} |"
            )
        lines.append("")
    lines += ["## Success rate per parameter", ""]
    for column in parameter_columns(rows):
        lines += [f"### `{column}`", "", "| value | samples | passed |", "|---|---:|---:|"]
        for label, members in _bins(rows, column):
            lines.append(f"| {label} | {len(members)} | {_rate(members)} |")
        lines.append("")
    lines += ["## Worst cases", ""]
    for metric in METRICS:
        ranked = [r for r in rows if r.get(metric.column) is not None]
        ranked.sort(key=lambda r: r[metric.column], reverse=metric.high_is_worse)
        if not ranked:
            continue
        lines += [
            f"### `{metric.column}` ({'highest' if metric.high_is_worse else 'lowest'})",
            "",
            "| sample | value | status | path | n |",
            "|---:|---:|---|---|---:|",
        ]
        for r in ranked[:WORST_CASES]:
            lines.append(
                f"| {r['sample']} | {_fmt(r[metric.column])} | {r['status']} | {_fmt(r.get('path.type'))} | "
                f"{_fmt(r.get('fleet.count'))} |"
            )
        lines.append("")
    failed = [r for r in rows if r["status"] in RAN_STATUSES and r["status"] != STATUS_PASSED]
    lines += ["## Failed samples", ""]
    if not failed:
        lines.append("None.")
    for r in failed:
        missed = [c[6:] for c in checks if r.get(c) == "failed"]
        why = ", ".join(missed) if missed else (r["error"] or r["status"])
        lines.append(f"- sample {r['sample']}: {r['status']} ({why}): `failed/sample-{r['sample']:05d}.yaml`")
    path = out_dir / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def write_plots(records: list[dict], out_dir: Path) -> list[Path]:
    """plots/<metric>.png: each main metric against every varying parameter (passed samples
    green, the others red)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = table_rows(records)
    params = parameter_columns(rows)
    if not rows or not params:
        return []
    plot_dir = out_dir / "plots"
    plot_dir.mkdir(exist_ok=True)
    paths = []
    cols = min(4, len(params))
    nrows = math.ceil(len(params) / cols)
    for metric in METRICS:
        data = [r for r in rows if r.get(metric.column) is not None]
        if not data:
            continue
        fig, axes = plt.subplots(nrows, cols, figsize=(3.2 * cols, 2.6 * nrows), squeeze=False)
        for ax, column in zip(axes.flat, params, strict=False):
            points = [r for r in data if r.get(column) is not None]
            values = [r[column] for r in points]
            numeric = all(isinstance(v, int | float) for v in values)
            if numeric:
                x = [float(v) for v in values]
            else:
                labels = sorted({str(v) for v in values})
                x = [labels.index(str(v)) for v in values]
                ax.set_xticks(range(len(labels)), labels, rotation=30, fontsize=7)
            colors = ["tab:green" if r["status"] == STATUS_PASSED else "tab:red" for r in points]
            ax.scatter(x, [r[metric.column] for r in points], c=colors, s=12)
            ax.set_xlabel(column, fontsize=8)
            ax.set_ylabel(metric.column, fontsize=8)
            ax.tick_params(labelsize=7)
            ax.locator_params(axis="y", nbins=4)
        for ax in list(axes.flat)[len(params) :]:
            ax.set_visible(False)
        fig.suptitle(f"{metric.column} (green: passed, red: not)", fontsize=10)
        fig.subplots_adjust(left=0.08, right=0.98, bottom=0.1, top=0.92, wspace=0.35, hspace=0.55)
        path = plot_dir / f"{metric.column}.png"
        fig.savefig(path, dpi=72)
        plt.close(fig)
        paths.append(path)
    return paths
