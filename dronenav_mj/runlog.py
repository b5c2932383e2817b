"""Live logs of a training run: metrics.csv appended every episode, TensorBoard scalars."""

from __future__ import annotations

import csv
import importlib.util
import io
import math
from collections import deque
from pathlib import Path
from typing import Any

METRIC_COLUMNS = (
    "episode",
    "env_steps",
    "return",
    "length",
    "success",
    "collision",
    "off_grid",
    "epsilon",
    "loss",
    "wall_s",
)
METRICS = "metrics.csv"
RATE_WINDOW = 100
"""Episodes the success and collision rates are taken over."""


def tensorboard_available() -> bool:
    """Whether the `tensorboard` package (the `tensorboard` extra) can be imported."""
    try:
        return importlib.util.find_spec("tensorboard") is not None
    except ValueError:  # present in sys.modules without a spec
        return False


def metrics_csv(rows: list[dict[str, Any]]) -> str:
    """CSV text of the metrics rows (base columns first, agent extras after)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=_columns(rows), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _fmt(v) for k, v in row.items()})
    return buf.getvalue()


def _columns(rows: list[dict[str, Any]]) -> list[str]:
    extras: list[str] = []
    for row in rows:
        for key in row:
            if key not in METRIC_COLUMNS and key not in extras:
                extras.append(key)
    return [*METRIC_COLUMNS, *extras]


def _fmt(value: Any) -> Any:
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return f"{value:.6g}"
    return value


def episodes_logged(run_dir: str | Path) -> int:
    """Episodes in a run directory's metrics.csv so far (0 when it has none yet)."""
    try:
        with open(Path(run_dir) / METRICS, "rb") as fh:
            lines = fh.read().count(b"\n")
    except OSError:
        return 0
    return max(0, lines - 1)


class RunLog:
    """Appends each episode's row to run_dir/metrics.csv and writes TensorBoard scalars there.

    `rows` are the episodes already done (a resumed run): the CSV is rewritten to exactly
    them and TensorBoard events from later steps are purged, so a resumed run logs as an
    uninterrupted one. `tensorboard=None` logs scalars whenever tensorboard is installed.
    """

    def __init__(
        self, run_dir: str | Path, rows: list[dict[str, Any]], tensorboard: bool | None = None
    ) -> None:
        self.path = Path(run_dir) / METRICS
        self.rows = list(rows)
        self.columns = _columns(self.rows)
        self.path.write_text(metrics_csv(self.rows))
        window = self.rows[-RATE_WINDOW:]
        self.recent = deque(((r["success"], r["collision"]) for r in window), maxlen=RATE_WINDOW)
        self.writer: Any = None
        if tensorboard or (tensorboard is None and tensorboard_available()):
            from torch.utils.tensorboard import SummaryWriter

            start = int(self.rows[-1]["env_steps"]) + 1 if self.rows else None
            self.writer = SummaryWriter(str(run_dir), purge_step=start, flush_secs=10)

    def episode(self, row: dict[str, Any]) -> None:
        """Log one finished episode."""
        self.rows.append(row)
        if any(key not in self.columns for key in row):
            self.columns = _columns(self.rows)
            self.path.write_text(metrics_csv(self.rows))
        else:
            buf = io.StringIO()
            writer = csv.DictWriter(buf, fieldnames=self.columns, lineterminator="\n")
            writer.writerow({k: _fmt(v) for k, v in row.items()})
            with self.path.open("a") as fh:
                fh.write(buf.getvalue())
        self.recent.append((row["success"], row["collision"]))
        if self.writer is not None:
            self._scalars(row)

    def _scalars(self, row: dict[str, Any]) -> None:
        step = int(row["env_steps"])
        add = self.writer.add_scalar
        add("charts/episodic_return", row["return"], step)
        add("charts/episodic_length", row["length"], step)
        n = len(self.recent)
        add("charts/success_rate", sum(s for s, _ in self.recent) / n, step)
        add("charts/collision_rate", sum(c for _, c in self.recent) / n, step)
        for tag, key in (
            ("charts/epsilon", "epsilon"),
            ("losses/td_loss", "loss"),
            ("eval/greedy_success", "greedy_success"),
        ):
            value = row.get(key)
            if isinstance(value, (int, float)) and math.isfinite(value):
                add(tag, value, step)
        if row["wall_s"] > 0:
            add("charts/SPS", step / row["wall_s"], step)

    def close(self) -> None:
        """Flush and close the TensorBoard writer (before the run directory is renamed)."""
        if self.writer is not None:
            self.writer.close()
            self.writer = None
