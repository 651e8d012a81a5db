"""Re-evaluate the designs a sweep could not balance, without and with ``--retry-settled``.

    PYTHONPATH=. python scripts/retry_failures.py \
        --csv docs/results/design/sweep_udds_hwfet_1920_seed1.csv.gz --json retry.json

Every design of the table stored with an ECMS error (not the ones a valid-only or screened
sweep did not run) is evaluated twice on a process pool, with the evaluator's default search
and with the retry on settled estimates (``evaluate_design(retry_settled=True)``), and the
outcomes are tallied by the error's kind: how many balance, how far behind the trace those
drive, which errors change, and the CPU time of each pass (docs/reproduction/ch4.md,
"Designs ECMS cannot balance").
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from hevgym.design.sweep import check_workers, failure_kind, load_table


def error_kind(message: str) -> str:
    """The TuningError kind an evaluator's error message reports, and its cycle."""
    cycle = next((c for c in ("udds", "hwfet") if f"'{c}'" in message), "?")
    return f"{failure_kind(message)} ({cycle})"


def timed(x: np.ndarray, retry_settled: bool) -> tuple[dict, float]:
    """``evaluate_design(x, retry_settled=...)`` and the worker's CPU time [s]."""
    from hevgym.design.evaluator import evaluate_design

    start = time.process_time()
    out = evaluate_design(x, retry_settled=retry_settled)
    return out, time.process_time() - start


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--csv", action="append", required=True, help="sweep table(s)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--limit", type=int, default=None, help="the first K failures only")
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    workers = check_workers(args.workers)
    rows = load_table(*args.csv)
    errors = rows["error"]
    failed = [
        i for i, e in enumerate(errors) if isinstance(e, str) and e and not e.startswith("not run")
    ][: args.limit]
    designs = rows["x"][failed]
    report: dict = {"sources": args.csv, "designs": len(failed), "passes": {}}
    outcomes = {}
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for retry in (False, True):
            start = time.perf_counter()
            pairs = list(pool.map(functools.partial(timed, retry_settled=retry), designs))
            outcomes[retry] = [r for r, _ in pairs]
            report["passes"]["retry_settled" if retry else "default"] = {
                "wall_s": time.perf_counter() - start,
                "cpu_s": sum(c for _, c in pairs),
                "balanced": sum(r["mpg_combined"] is not None for r in outcomes[retry]),
            }
    tally: Counter = Counter()
    speed_errors = []
    newly = []  # the designs the retry balances
    for k, stored, before, after in zip(
        rows["idx"][failed], errors[failed], outcomes[False], outcomes[True], strict=True
    ):
        if after["mpg_combined"] is not None:
            now = "balanced"
            speed_errors.append(after["max_speed_error_mps"])
            newly.append(
                {
                    "idx": int(k),
                    "mpg_combined": after["mpg_combined"],
                    "max_speed_error_mps": after["max_speed_error_mps"],
                    "feasible": after["feasible"],
                    "violations": after["violations"],
                }
            )
        else:
            now = error_kind(after["error"])
        tally[f"{error_kind(stored)} -> {now}"] += 1
        if (before["error"] or "")[:60] != stored[:60]:
            tally["default differs from the stored error"] += 1
    report["stored -> with retry"] = dict(sorted(tally.items()))
    if speed_errors:
        report["balanced: largest speed error behind the trace [m/s]"] = [
            min(speed_errors),
            max(speed_errors),
        ]
        report["balanced: feasible"] = sum(bool(d["feasible"]) for d in newly)
    report["balanced by the retry"] = newly
    print(json.dumps(report, indent=2))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
