"""Items -> fan-out -> store: the resumable loop every experiment runs, with a progress bar."""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass
from typing import Any

from usn_drake.experiments.fanout import FanOut, Params, WorkFn, fan_out
from usn_drake.experiments.store import ResultStore


@dataclass
class RunStats:
    items: int          # items of the experiment (before --limit)
    selected: int       # items this run was asked for (after --limit)
    skipped: int        # of those, already stored
    ran: int            # finished now
    failed: int         # raised now (in errors.jsonl; re-run to retry)
    wall_s: float


def run_items(fn: WorkFn, items: list[tuple[str, Params]], store: ResultStore, how: FanOut,
              limit: int | None = None, desc: str = "items", progress: bool = True) -> RunStats:
    """Run the first ``limit`` items (all when None) whose keys are not stored yet."""
    from tqdm import tqdm

    keys = [k for k, _ in items]
    if len(set(keys)) != len(keys):
        raise ValueError("work item keys must be unique")
    selected = items[:limit] if limit else items
    done = store.done_keys()
    todo = [(k, p) for k, p in selected if k not in done]
    t0 = time.perf_counter()
    ran = failed = 0
    with tqdm(total=len(selected), initial=len(selected) - len(todo), desc=desc, unit="item",
              disable=not progress, smoothing=0.1) as bar, contextlib.closing(fan_out(fn, todo, how)) as rows:
        for row in rows:   # closing: an interrupt here stops a pool's workers now, not at garbage collection
            if "error" in row:
                store.append_error(row)
                failed += 1
                bar.write(f"{row['key']}: {row['error']}")
            else:
                store.append(row)
                ran += 1
            bar.update(1)
    return RunStats(len(items), len(selected), len(selected) - len(todo), ran, failed,
                    round(time.perf_counter() - t0, 2))


def ordered_rows(store: ResultStore, items: list[tuple[str, Any]]) -> list[dict[str, Any]]:
    """Stored rows in item order (rows of keys no longer listed are left out)."""
    by_key = {r["key"]: r for r in store.rows()}
    return [by_key[k] for k, _ in items if k in by_key]
