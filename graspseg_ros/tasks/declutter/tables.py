"""The tables of a declutter run and of a benchmark: Markdown (metrics, episodes, attempts, benchmark rows) and CSV."""
from __future__ import annotations

import csv
import math
from dataclasses import fields
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from graspseg_ros.tasks.declutter.records import AttemptRecord, EpisodeRecord, float_or_nan, stage_names

_NAN = float("nan")
Table = tuple[tuple[str, ...], list[tuple[Any, ...]]]  # (header, rows of cells), rendered as Markdown or HTML


def num(value: Any) -> float:
    """A metric value as float, NaN for None / missing."""
    try:
        return float_or_nan(value)
    except (TypeError, ValueError):
        return _NAN


def fmt(value: Any, digits: int = 2) -> str:
    x = num(value)
    return f"{x:.{digits}f}" if math.isfinite(x) else "n/a"


def _pct(value: Any) -> str:
    x = num(value)
    return f"{100.0 * x:.1f}" if math.isfinite(x) else "n/a"


def _cell(text: Any) -> str:
    """Text safe inside a Markdown table cell."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def counts_text(counts: Mapping[str, Any] | None) -> str:
    """'reason (n), reason (n)' in the dict's order; '-' when empty."""
    return ", ".join(f"{k} ({v})" for k, v in (counts or {}).items()) or "-"


def _md_table(header: Sequence[str], body: Iterable[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(_cell(h) for h in header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in body]
    return "\n".join(lines) + "\n"


def top_failure_reasons(metrics: Mapping[str, Any], count: int = 3) -> str:
    """'reason (n), reason (n)' of the most frequent failure reasons; '-' when none."""
    reasons = metrics.get("failure_reasons") or {}
    ordered = sorted(reasons.items(), key=lambda kv: (-int(kv[1]), kv[0]))[:count]
    return ", ".join(f"{k} ({int(v)})" for k, v in ordered) or "-"


def metrics_table(metrics: Mapping[str, Any]) -> Table:
    """A two-column table (metric, value) of an :func:`episode_metrics` dict."""
    plan = metrics.get("planning_time_s") or {}
    execution = metrics.get("execution_time_s") or {}
    wall = metrics.get("wall_time_per_attempt_s") or {}
    rows = [
        ("episodes", metrics.get("episodes", 0)),
        ("attempts", metrics.get("attempts", 0)),
        ("successes", metrics.get("successes", 0)),
        ("GSR %", _pct(metrics.get("gsr"))),
        ("GSR % of executed grasps (planning failures)",
         f"{_pct(metrics.get('gsr_executed'))} ({metrics.get('planning_failures', 0)})"),
        ("objects present / removed", f"{metrics.get('objects_present', 0)} / {metrics.get('objects_removed', 0)}"),
        ("DR % (pooled)", _pct(metrics.get("dr"))),
        ("DR % (mean per episode)", _pct(metrics.get("dr_mean_per_episode"))),
        ("DR % of graspable objects", _pct(metrics.get("dr_graspable"))),
        ("objects taken off the hand by the world", metrics.get("objects_taken_off_hand", 0)),
        ("OS mean (n)", f"{fmt(metrics.get('os_mean'), 3)} ({metrics.get('os_count', 0)})"),
        ("OE mean (n)", f"{fmt(metrics.get('oe_mean'), 3)} ({metrics.get('oe_count', 0)})"),
        ("planning s (mean / median)", f"{fmt(plan.get('mean'))} / {fmt(plan.get('median'))}"),
        ("execution s (mean / median)", f"{fmt(execution.get('mean'))} / {fmt(execution.get('median'))}"),
        ("wall s per attempt (mean / median / p90)",
         f"{fmt(wall.get('mean'))} / {fmt(wall.get('median'))} / {fmt(wall.get('p90'))}"),
    ]
    for stage, value in (metrics.get("stage_time_s") or {}).items():
        rows.append((f"stage {stage} s (mean)", fmt(value)))
    rows.append(("failure reasons", counts_text(metrics.get("failure_reasons"))))
    rows.append(("stop reasons", counts_text(metrics.get("stop_reasons"))))
    return ("metric", "value"), rows


def episodes_table(episodes: Sequence[EpisodeRecord]) -> Table:
    """One row per episode: its seed, stop reason, counts and the objects left on the table (name, footprint
    width, world x, y and why), when known, and those the world took off the hand."""
    header = ("ep", "seed", "stop", "attempts", "successes", "removed / present", "left on the table")

    def left(e: EpisodeRecord) -> str:
        items = [f"{o['name']} {fmt(100.0 * o['footprint_width_m'], 1)} cm at ({fmt(o['x'])}, {fmt(o['y'])})"
                 + (f" ({o['why']})" if o.get("why") else "") for o in e.objects_left]
        items += [f"{name} (taken off the hand)" for name in e.objects_taken_off_hand]
        return ", ".join(items) or "-"

    body = [(e.episode, e.scenario.get("seed", ""), e.stop_reason, e.attempts, e.successes,
             f"{e.objects_removed} / {e.objects_present}", left(e)) for e in episodes]
    return header, body


def attempts_table(attempts: Sequence[AttemptRecord]) -> Table:
    """One row per attempt."""
    header = ("ep", "#", "object", "id", "q", "width mm", "result", "OS", "OE", "plan s", "exec s", "wall s",
              "objects before -> after", "message")
    body = [(a.episode, a.attempt, a.object_name or "?", a.instance_id, fmt(a.grasp_quality),
             fmt(a.grasp_width_m * 1000.0, 1), a.outcome, fmt(a.os_score, 3), fmt(a.oe_score, 3),
             fmt(a.planning_time_s), fmt(a.execution_time_s), fmt(a.wall_time_s),
             f"{a.objects_on_table_before} -> {a.objects_on_table_after}", a.message) for a in attempts]
    return header, body


def metrics_markdown(metrics: Mapping[str, Any]) -> str:
    return _md_table(*metrics_table(metrics))


def episodes_markdown(episodes: Sequence[EpisodeRecord]) -> str:
    return _md_table(*episodes_table(episodes))


def attempts_markdown(attempts: Sequence[AttemptRecord]) -> str:
    return _md_table(*attempts_table(attempts))


def markdown_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The benchmark table: one Markdown row per benchmark row ({'label', 'scenario', 'robot', 'methods',
    'metrics'}); percentages with one decimal, 'n/a' for NaN / missing values."""
    header = ("label", "scenario", "robot", "episodes", "attempts", "GSR %", "GSR % executed", "DR %",
              "DR % graspable", "OS", "OE", "planning s", "wall s per attempt", "top failure reasons")
    body = []
    for row in rows:
        m = row.get("metrics") or {}
        body.append((row.get("label", ""), row.get("scenario", ""), row.get("robot", ""), m.get("episodes", 0),
                     m.get("attempts", 0), _pct(m.get("gsr")), _pct(m.get("gsr_executed")), _pct(m.get("dr")),
                     _pct(m.get("dr_graspable")),
                     fmt(m.get("os_mean"), 3),
                     fmt(m.get("oe_mean"), 3), fmt((m.get("planning_time_s") or {}).get("mean")),
                     fmt((m.get("wall_time_per_attempt_s") or {}).get("mean"), 1), top_failure_reasons(m)))
    return _md_table(header, body)


_CSV_SCALARS = [f.name for f in fields(AttemptRecord) if f.name not in ("stage_times_s", "images")]


def _csv_value(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return ""
    return value


def write_attempts_csv(path: str | Path, attempts: Sequence[AttemptRecord]) -> None:
    """One row per attempt: the scalar fields, a column stage_<name>_s per stage (empty when absent or NaN) and
    ``images`` as 'key=path' joined by ';'."""
    stages = stage_names(attempts)
    header = _CSV_SCALARS + [f"stage_{s}_s" for s in stages] + ["images"]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for att in attempts:
            row = [_csv_value(getattr(att, name)) for name in _CSV_SCALARS]
            row += [_csv_value(att.stage_times_s.get(s, _NAN)) for s in stages]
            row.append(";".join(f"{k}={v}" for k, v in att.images.items()))
            writer.writerow(row)


def _methods_text(methods: Any) -> str:
    if isinstance(methods, Mapping):
        return ";".join(f"{k}={v}" for k, v in methods.items())
    return str(methods or "")


def write_benchmark_csv(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """One CSV row per benchmark row: identity columns, counts, rates (fractions, not %), scores and times."""
    header = ["label", "scenario", "robot", "methods", "episodes", "attempts", "successes", "gsr", "gsr_executed",
              "planning_failures", "objects_present",
              "objects_removed", "dr", "dr_mean_per_episode", "os_mean", "os_count", "oe_mean", "oe_count",
              "planning_time_mean_s", "planning_time_median_s", "wall_time_per_attempt_mean_s",
              "wall_time_per_attempt_median_s", "wall_time_per_attempt_p90_s", "top_failure_reasons"]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for row in rows:
            m = row.get("metrics") or {}
            plan = m.get("planning_time_s") or {}
            wall = m.get("wall_time_per_attempt_s") or {}
            values = [row.get("label", ""), row.get("scenario", ""), row.get("robot", ""),
                      _methods_text(row.get("methods")), m.get("episodes", 0), m.get("attempts", 0),
                      m.get("successes", 0), num(m.get("gsr")), num(m.get("gsr_executed")),
                      m.get("planning_failures", 0), m.get("objects_present", 0),
                      m.get("objects_removed", 0), num(m.get("dr")), num(m.get("dr_mean_per_episode")),
                      num(m.get("os_mean")), m.get("os_count", 0), num(m.get("oe_mean")), m.get("oe_count", 0),
                      num(plan.get("mean")), num(plan.get("median")), num(wall.get("mean")),
                      num(wall.get("median")), num(wall.get("p90")), top_failure_reasons(m, count=5)]
            writer.writerow([_csv_value(v) for v in values])
