"""Sweep results as rows: JSON records and a flat CSV table (one row per run)."""

from __future__ import annotations

import json
from typing import Any, Iterable

from app.spreadsheet import write_csv
from app.store import ItemRecord

__all__ = ["run_record", "flatten_metrics", "results_csv", "CSV_FIXED_COLUMNS"]

#: The first columns of the CSV, before the parameters and the metrics.
CSV_FIXED_COLUMNS = ["index", "status", "message", "t_stop"]


def run_record(item: ItemRecord) -> dict[str, Any]:
    """One run as JSON: index, swept parameters, status, message, t_stop, metrics."""
    return {"index": item.idx, "params": item.params or {}, "status": item.status, "message": item.message,
            "t_stop": item.t_stop, "metrics": item.metrics}


def flatten_metrics(metrics: dict[str, Any] | None) -> dict[str, Any]:
    """Per-joint lists become one column per joint: ``rms_error`` -> ``rms_error_0``, ``rms_error_1`` ..."""
    out: dict[str, Any] = {}
    for k, v in (metrics or {}).items():
        if isinstance(v, list):
            for j, x in enumerate(v):
                out[f"{k}_{j}"] = x
        else:
            out[k] = v
    return out


def _cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, (dict, list)):
        return json.dumps(v, separators=(",", ":"))
    return v


def results_csv(items: Iterable[ItemRecord]) -> str:
    """The CSV table: fixed columns, then one column per swept path, then the flattened metrics.

    Floats are written with ``repr`` (the shortest round-tripping form), so
    parsing the table gives back exactly the JSON results; an absent value
    (a failed run's metrics) is an empty cell, a list-valued parameter is JSON.
    """
    rows = []
    param_cols: dict[str, None] = {}
    metric_cols: dict[str, None] = {}
    for it in items:
        params = it.params or {}
        metrics = flatten_metrics(it.metrics)
        param_cols.update(dict.fromkeys(params))
        metric_cols.update(dict.fromkeys(metrics))
        rows.append((it, params, metrics))
    header = CSV_FIXED_COLUMNS + list(param_cols) + [m for m in metric_cols if m not in param_cols]
    metric_names = header[len(CSV_FIXED_COLUMNS) + len(param_cols):]
    return write_csv(header, ([_cell(v) for v in (it.idx, it.status, it.message, it.t_stop)]
                              + [_cell(params.get(c)) for c in param_cols]
                              + [_cell(metrics.get(c)) for c in metric_names] for it, params, metrics in rows))
