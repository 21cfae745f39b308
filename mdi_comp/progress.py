"""Progress and log events: a bar on a terminal, farm-parsable lines elsewhere, or JSON.

Every event goes to one place (stderr by default) and is flushed at once, so a farm manager
that tails the log sees ``Progress: N%`` and ``ALF_PROGRESS N%`` as they happen.
"""

from __future__ import annotations

import json
import sys
import time

from .frames import frame_name


class Reporter:
    """Receives a job's events.

    Parameters
    ----------
    total : int
        Frames (or tasks) in the job.
    log_format : str
        ``"text"`` or ``"json"`` (one JSON object per line per event).
    verbosity : int
        -1 quiet (errors only), 0 normal, 1 verbose (per-frame timings).
    stream : file-like or None
        Where events go (stderr).
    """

    def __init__(self, total: int, log_format: str = "text", verbosity: int = 0, stream=None):
        self.total = max(int(total), 1)
        self.done = 0
        self.json = log_format == "json"
        self.verbosity = verbosity
        self.stream = stream or sys.stderr
        self._bar = None
        self._last_percent = -1
        if not self.json and verbosity >= 0 and _isatty(self.stream):
            try:
                from tqdm import tqdm

                self._bar = tqdm(total=self.total, unit="frame", file=self.stream,
                                 dynamic_ncols=True)
            except ImportError:  # pragma: no cover - tqdm is a dependency
                self._bar = None

    def _emit(self, event: str, **fields) -> None:
        if self.json:
            rec = {"event": event, "time": round(time.time(), 3), **fields}
            print(json.dumps(rec, default=str), file=self.stream, flush=True)

    def _line(self, text: str) -> None:
        if self._bar is not None:
            self._bar.write(text, file=self.stream)
        else:
            print(text, file=self.stream, flush=True)

    def frame_start(self, frame) -> None:
        self._emit("frame_start", frame=frame)
        if not self.json and self.verbosity > 0:
            self._line(f"mdi-comp: frame {frame_name(frame)}: started")

    def frame_end(self, frame, seconds: dict, paths: list[str], skipped: bool = False) -> None:
        self._emit("frame_end", frame=frame, seconds=seconds, paths=paths, skipped=skipped)
        if not self.json and self.verbosity > 0:
            what = "skipped (outputs exist)" if skipped else f"{seconds.get('total', 0):.2f} s"
            self._line(f"mdi-comp: frame {frame_name(frame)}: {what}")
        self._advance()

    def frame_failed(self, frame, message: str) -> None:
        self._emit("error", frame=frame, message=message)
        if not self.json:
            self._line(f"mdi-comp: error: frame {frame_name(frame)}: {message}")
        self._advance()

    def warning(self, message: str, frame=None) -> None:
        self._emit("warning", frame=frame, message=message)
        if not self.json and self.verbosity >= 0:
            self._line(f"mdi-comp: warning: {message}")

    def error(self, message: str) -> None:
        self._emit("error", message=message)
        if not self.json:
            self._line(f"mdi-comp: error: {message}")

    def _advance(self) -> None:
        self.done += 1
        percent = int(100 * self.done / self.total)
        if self._bar is not None:
            self._bar.update(1)
            if self.done >= self.total:
                self._bar.close()
            return
        if percent == self._last_percent:
            return
        self._last_percent = percent
        self._emit("progress", percent=percent, done=self.done, total=self.total)
        if not self.json and self.verbosity >= 0:
            self._line(f"Progress: {percent}%")
            self._line(f"ALF_PROGRESS {percent}%")

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _isatty(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False
