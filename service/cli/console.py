"""What the command line shows on a terminal: rich progress bars on stderr, rich tables
on stdout, and the notes ``--quiet`` silences.

`Steps` draws one progress bar per long step (the spans, span mode's or exact mode's
pairs, admissible ranges, the paving, swept volumes, the report, the figures, the
scene) on stderr, and only when stderr is a terminal and ``--quiet`` is not given: a
pipe, a log file or a CI job gets none of it. Its `Steps.core` is the plain callback
the use cases (`cablespan.service.usecases`) call with their progress dicts: the core
counts its work and never sees rich.

`print_table` prints a rich `Table` to stdout: with colours on a terminal, else as
plain text without an escape code and without wrapping (the text tests compare).
``--json`` never goes through here: its output is `json.dumps` of the report.
"""

from __future__ import annotations

import argparse
import io
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

from rich.console import Console
from rich.table import Table
from rich.text import Text

if TYPE_CHECKING:
    from rich.progress import Progress, TaskID

# How each stage of the use cases' progress dicts is named on its bar.
STAGE_NAMES = {
    "spans": "spans",
    "verify": "span mode pairs",
    "exact": "exact mode pairs",
    "admissible": "admissible ranges",
    "paving": "paving",
}
# The colour of each verdict or status in a table on a terminal.
VERDICT_STYLES = {
    "collision": "bold red",
    "contact": "yellow",
    "clear": "green",
    "undecided": "magenta",
    "uncertified": "magenta",
}


def is_quiet(args: argparse.Namespace) -> bool:
    return bool(getattr(args, "quiet", False))


def note(args: argparse.Namespace, text: str) -> None:
    """A non-essential line on stderr (which file was written), unless ``--quiet``."""
    if not is_quiet(args):
        print(text, file=sys.stderr)


def shows_progress(args: argparse.Namespace) -> bool:
    """Progress bars only on a terminal's stderr, and never with ``--quiet``."""
    return not is_quiet(args) and sys.stderr.isatty()


class Steps:
    """The progress bars of one command on stderr (nothing at all when not `enabled`).

    ``with Steps(enabled) as steps:`` starts the display; `step` shows a step that
    counts nothing (a spinner and its time), `count` one that counts items, and
    `core` takes the use cases' progress dicts. Finished steps stay on screen with
    their time.
    """

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self._tasks: dict[str, TaskID] = {}
        self._progress: Progress | None = None
        if enabled:  # rich's progress display loads only for a terminal
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                SpinnerColumn,
                TextColumn,
                TimeElapsedColumn,
            )

            self._progress = Progress(
                SpinnerColumn(finished_text="✓"),
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[detail]}"),
                TimeElapsedColumn(),
                console=Console(file=sys.stderr),
                # stdout stays the results' own, never routed through the display.
                redirect_stdout=False,
                redirect_stderr=False,
            )

    def __enter__(self) -> Steps:
        if self._progress is not None:
            self._progress.start()
        return self

    def __exit__(self, kind: object, *exc: object) -> None:
        if self._progress is None:
            return
        if kind is None:  # every step ended with the command's work
            for name in list(self._tasks):
                self.finish(name)
        self._progress.stop()

    def _task(self, name: str, description: str | None = None) -> TaskID | None:
        if self._progress is None:
            return None
        if name not in self._tasks:
            self._tasks[name] = self._progress.add_task(description or name, total=None, detail="")
        return self._tasks[name]

    def update(
        self,
        name: str,
        done: int | None = None,
        total: int | None = None,
        detail: str = "",
        description: str | None = None,
    ) -> None:
        """Step ``name`` has done ``done`` of ``total`` items (None: not counted)."""
        task = self._task(name, description)
        if task is None or self._progress is None:
            return
        fields: dict[str, Any] = {"detail": detail}
        if total is not None:
            fields["total"] = total
        if done is not None:
            fields["completed"] = done
        self._progress.update(task, **fields)

    def finish(self, name: str) -> None:
        """Step ``name`` is done (its bar full, its clock stopped)."""
        task = self._tasks.get(name)
        if task is None or self._progress is None:
            return
        total = next(t.total for t in self._progress.tasks if t.id == task) or 1
        self._progress.update(task, total=total, completed=total)
        self._progress.stop_task(task)

    @contextmanager
    def step(self, name: str) -> Iterator[None]:
        """A step that counts nothing (a spinner, then ✓ and its time)."""
        self._task(name)
        try:
            yield
        finally:
            self.finish(name)

    def count(self, name: str, items: Sequence[Any]) -> Iterator[Any]:
        """``items`` one by one, counted on step ``name``'s bar."""
        self.update(name, 0, len(items))
        for k, item in enumerate(items):
            yield item
            self.update(name, k + 1, len(items))
        self.finish(name)

    def core(self, report: dict[str, Any]) -> None:
        """The use cases' progress callback (`cablespan.service.usecases.Progress`)."""
        stage = report.get("stage")
        if self._progress is None or stage not in STAGE_NAMES:
            return
        name = STAGE_NAMES[stage] + (f" {report['item']}" if "item" in report else "")
        if stage == "spans":
            self.finish(name)
            return
        for earlier in ("spans", "verify") if stage == "exact" else ("spans",):
            self.finish(STAGE_NAMES[earlier])  # a stage starts once the one before ended
        done, total = report.get("pairs_done"), report.get("pairs_total")
        detail = ""
        if stage == "exact":
            detail = (
                f"cable {report['cable']} × {report['link']}: {report['nodes']} nodes, "
                f"[{report['lower_m'] * 1e3:.1f}, {report['upper_m'] * 1e3:.1f}] mm"
            )
        self.update(name, done, total, detail)
        if done is not None and total is not None and done >= total and stage != "exact":
            self.finish(name)


def verdict_text(verdict: str) -> Text:
    """A verdict cell, coloured on a terminal."""
    return Text(verdict, style=VERDICT_STYLES.get(verdict, ""))


def table(columns: Sequence[str], right: Sequence[int] = ()) -> Table:
    """A borderless table with these column headers (the columns in ``right`` are
    right-aligned numbers), two spaces between columns, as a terminal prints it."""
    out = Table(box=None, pad_edge=False, padding=(0, 1), show_edge=False)
    for k, name in enumerate(columns):
        out.add_column(name, justify="right" if k in right else "left", no_wrap=True)
    return out


def table_text(tab: Table) -> str:
    """``tab`` as plain text: no colour or escape code, no wrapping, no trailing space."""
    buffer = io.StringIO()
    Console(
        file=buffer, width=1_000_000, color_system=None, force_terminal=False, highlight=False
    ).print(tab)
    return "\n".join(line.rstrip() for line in buffer.getvalue().splitlines())


def print_table(tab: Table) -> None:
    """Print ``tab`` on stdout: rich's rendering on a terminal, else `table_text`."""
    if sys.stdout.isatty():
        Console(file=sys.stdout, highlight=False).print(tab)
    else:
        print(table_text(tab))


def print_blocks(blocks: Sequence[Any]) -> None:
    """Print plain lines with `print` and rich tables with `print_table`, in order."""
    for block in blocks:
        if isinstance(block, Table):
            print_table(block)
        else:
            print(block)
