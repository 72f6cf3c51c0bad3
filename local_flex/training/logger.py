"""Metrics log: one long-format CSV (``step, name, value``), mirrored to TensorBoard when it is installed.

Names are namespaced ``train/``, ``eval/``, ``loss/``, ``time/`` (docs/training.md lists them). Resuming a run
drops the rows logged after the checkpoint so that the log reads as if the run had never stopped.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path


class MetricLogger:
    """Append-only metrics log of a run folder.

    Args:
        folder: the run folder (``metrics.csv`` goes there, TensorBoard events under ``tensorboard/``).
        resume_step: when resuming, rows with a step above it are dropped.
        tensorboard: mirror to TensorBoard if ``torch.utils.tensorboard`` can be imported.
    """

    def __init__(self, folder: str | os.PathLike, resume_step: int | None = None, tensorboard: bool = True):
        self.path = Path(folder) / "metrics.csv"
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if resume_step is not None and self.path.exists():
            with self.path.open() as f:
                rows = [r for r in csv.reader(f)][1:]
            kept = [r for r in rows if int(r[0]) <= resume_step]
            with self.path.open("w", newline="") as f:
                writer = csv.writer(f)
                writer.writerow(["step", "name", "value"])
                writer.writerows(kept)
        elif not self.path.exists() or resume_step is None:
            with self.path.open("w", newline="") as f:
                csv.writer(f).writerow(["step", "name", "value"])
        self._tb = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter

                self._tb = SummaryWriter(str(Path(folder) / "tensorboard"))
            except ImportError:
                self._tb = None

    def log(self, step: int, metrics: dict[str, float]) -> None:
        with self.path.open("a", newline="") as f:
            writer = csv.writer(f)
            for name, value in metrics.items():
                writer.writerow([step, name, f"{float(value):.8g}"])
        if self._tb is not None:
            for name, value in metrics.items():
                self._tb.add_scalar(name, float(value), step)

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
